"""The `s2r` command line. Each command imports its stage of the pipeline lazily."""

from __future__ import annotations

import json
import os

import click

from s2r import __version__


def _threads() -> None:
    """numpy's BLAS threads fight MuJoCo's for the cores (SPEC §9)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="s2r")
def main() -> None:
    """s2r: train stage-wise acrobatic skills in MuJoCo and deploy them on a Unitree Go1.

    Pipeline: train-teacher -> distill -> export onnx -> deploy -> compare.
    """
    _threads()


@main.command()
@click.option("--task", "only", default=None, help="Show one task only.")
def tasks(only: str | None) -> None:
    """List the stage-wise tasks: robot, stages, transitions, rewards, costs and thresholds."""
    from s2r.tasks import TASK_NAMES, get_task

    for name in [only] if only else TASK_NAMES:
        t = get_task(name)
        click.echo(f"{t.name}  (robot {t.robot}, {t.episode_s:g} s episodes, command {t.command})")
        click.echo(f"  {t.description}")
        click.echo(f"  stages: {' -> '.join(t.stages)}")
        for tr in t.transitions:
            click.echo(f"    {tr.src} -> {tr.dst}: {tr.when.text}")
        click.echo(f"  fail: {t.fail.text}")
        click.echo(f"  success: {t.success.text}")
        click.echo("  rewards (preference):")
        for r in t.rewards:
            click.echo(f"    {r.name} ({r.preference:g})")
            for st in t.stages:
                if st in r.per_stage:
                    click.echo(f"      {st:>10}: {r.per_stage[st].text}")
        click.echo("  costs (threshold d; a stage without a formula outputs d):")
        for c in t.costs:
            click.echo(f"    {c.name} (d={c.threshold:g})")
            for st in t.stages:
                text = c.per_stage[st].text if st in c.per_stage else f"= d ({c.threshold:g})"
                click.echo(f"      {st:>10}: {text}")
        click.echo("")


@main.group()
def bench() -> None:
    """Benchmarks, printed as one JSON object."""


@bench.command("sim")
@click.option("--task", default="go1-backflip", show_default=True)
@click.option("--envs", default=1024, show_default=True, help="Environments in the batch.")
@click.option("--seconds", default=20.0, show_default=True, help="Total measuring time.")
@click.option("--threads", default=2, show_default=True, help="MuJoCo batch threads.")
@click.option(
    "--contact",
    default="elliptic",
    show_default=True,
    type=click.Choice(["elliptic", "fast", "menagerie"]),
    help="Contact model preset.",
)
@click.option(
    "--randomization",
    default="off",
    show_default=True,
    help="Randomization preset (wtw, off, wide) or JSON file.",
)
@click.option("--json", "as_json", is_flag=True, help="Print JSON only.")
def bench_sim_cmd(task, envs, seconds, threads, contact, randomization, as_json) -> None:
    """Env control steps/s against raw MuJoCo stepping the same model on the same threads."""
    from randomization.config import load_randomization
    from s2r.bench import bench_sim

    res = bench_sim(task, envs, seconds, threads, load_randomization(randomization), contact)
    res["randomization"] = randomization
    click.echo(json.dumps(res) if as_json else json.dumps(res, indent=2))


@bench.command("policy")
@click.option("--onnx", "onnx_path", required=True, help="Exported policy (.onnx).")
@click.option(
    "--checkpoint",
    default=None,
    help="The checkpoint it was exported from, for the torch eager comparison (sha-checked).",
)
@click.option("--iters", default=10000, show_default=True, help="Timed inferences per side.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON only.")
def bench_policy_cmd(onnx_path, checkpoint, iters, as_json) -> None:
    """Batch-1 latency (p50/p99) of the deploy wrapper against torch eager, 1 thread each."""
    from s2r.contract import ContractError
    from student.bench import bench_policy
    from teacher.checkpoint import CheckpointError

    try:
        res = bench_policy(onnx_path, checkpoint, iters=iters)
    except (ContractError, CheckpointError) as e:
        raise click.ClickException(str(e)) from None
    click.echo(json.dumps(res) if as_json else json.dumps(res, indent=2))


@main.group()
def export() -> None:
    """Export policies for deployment."""


@export.command("onnx")
@click.option("--checkpoint", required=True, help="Teacher or student checkpoint (or run dir).")
@click.option("--out", required=True, help="Output file, e.g. exported/go1-backflip.onnx.")
@click.option("--tol", default=1e-5, show_default=True, help="Max abs error vs torch.")
def export_onnx_cmd(checkpoint, out, tol) -> None:
    """ONNX with the normalizer in the graph, dynamic batch and the policy contract."""
    from s2r.contract import ContractError
    from student.export import ExportError, export_onnx
    from teacher.checkpoint import CheckpointError

    try:
        r = export_onnx(checkpoint, out, tol=tol)
    except (ExportError, ContractError, CheckpointError) as e:
        raise click.ClickException(str(e)) from None
    c = r.contract
    ios = "obs, h_in -> action, h_out" if c.recurrent_state else "obs -> action"
    click.echo(f"exported {c.kind} {c.arch} ({c.robot} {c.task}) to {r.path}: {ios}")
    click.echo(f"  obs {c.obs_dim} (history {c.history}), action {c.action_dim}, opset 17")
    click.echo(f"  checkpoint sha256 {c.checkpoint_sha256}")
    checks = ", ".join(f"{k} {v:.3g}" for k, v in r.errors.items())
    click.echo(
        f"  max error onnxruntime vs torch, |diff| / (1 + |action|): {r.max_error:.3g} "
        f"({checks}; tol {tol:g})"
    )


from student.cli import distill_cmd  # noqa: E402
from teacher.cli import eval_cmd, plot_training_cmd, train_teacher_cmd  # noqa: E402

main.add_command(train_teacher_cmd)
main.add_command(eval_cmd)
main.add_command(distill_cmd)
main.add_command(plot_training_cmd)

from hardware.cli import deploy_cmd, fake_robot_cmd  # noqa: E402

main.add_command(deploy_cmd)
main.add_command(fake_robot_cmd)

from s2r.compare import compare_cmd  # noqa: E402

main.add_command(compare_cmd)

if __name__ == "__main__":  # pragma: no cover
    main()
