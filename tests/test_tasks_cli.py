"""`s2r tasks`: every task with its stages, transitions, reward and cost terms, thresholds."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from s2r.cli import main
from s2r.tasks import TASK_NAMES, get_task

SIX = ("go1-backflip", "go1-sideflip", "go1-sideroll", "go1-twohand", "h1-backflip", "h1-twohand")


def _blocks(out: str) -> dict[str, str]:
    """The listing split into one block of text per task (a block starts at column 0)."""
    blocks, name = {}, None
    for line in out.splitlines():
        if line and not line.startswith(" "):
            name = line.split()[0]
            blocks[name] = ""
        if name:
            blocks[name] += line + "\n"
    return blocks


def test_six_tasks_are_declared():
    assert TASK_NAMES == SIX
    for name in SIX:
        t = get_task(name)
        assert t.name == name and t.validate() is t


def test_tasks_lists_stages_terms_and_thresholds():
    res = CliRunner().invoke(main, ["tasks"])
    assert res.exit_code == 0, res.output
    blocks = _blocks(res.output)
    assert tuple(blocks) == SIX
    for name, text in blocks.items():
        t = get_task(name)
        assert f"robot {t.robot}" in text and f"{t.episode_s:g} s episodes" in text
        assert "stages: " + " -> ".join(t.stages) in text
        for tr in t.transitions:
            assert f"{tr.src} -> {tr.dst}: {tr.when.text}" in text
        assert f"fail: {t.fail.text}" in text
        for r in t.rewards:
            assert f"{r.name} ({r.preference:g})" in text
            for st, expr in r.per_stage.items():
                assert f"{st:>10}: {expr.text}" in text
        for c in t.costs:
            assert f"{c.name} (d={c.threshold:g})" in text
            for st in t.stages:  # a stage without a formula shows that it outputs d
                want = c.per_stage[st].text if st in c.per_stage else f"= d ({c.threshold:g})"
                assert f"{st:>10}: {want}" in text


def test_backflip_listing_matches_table_one():
    out = CliRunner().invoke(main, ["tasks", "--task", "go1-backflip"]).output
    assert "stand -> sit -> jump -> air -> land" in out
    for reward in ("height", "balance", "velocity", "energy", "style"):
        assert f"    {reward} (1)" in out
    for cost, d in (
        ("foot_contact", 0.25),
        ("body_contact", 0.025),
        ("joint_position", 0.025),
        ("joint_velocity", 0.025),
        ("joint_torque", 0.025),
    ):
        assert f"    {cost} (d={d:g})" in out
    assert "air -> land: (half turn done (x_B.z < 0 and z_B.z < 0 held once))" in out
    assert "stand: = d (0.25)" in out  # foot contact is only defined in jump


def test_unknown_task_is_refused():
    res = CliRunner().invoke(main, ["tasks", "--task", "go1-moonwalk"])
    assert res.exit_code != 0
    assert "unknown task" in str(res.exception)


@pytest.mark.parametrize("task", ["go1-backflip"])
def test_bench_sim_prints_json(menagerie_root, task):
    res = CliRunner().invoke(
        main,
        [
            "bench",
            "sim",
            "--task",
            task,
            "--envs",
            "4",
            "--seconds",
            "0.4",
            "--threads",
            "1",
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    for key in ("env_steps_per_s", "raw_steps_per_s", "ratio", "physics_steps_per_s", "max_rss_mb"):
        assert out[key] > 0
    assert out["task"] == task and out["randomization"] == "off"
