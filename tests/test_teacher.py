"""CoMOPPO learner: known-answer constrained problem, GAE, checkpoints, kill -9 and resume."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from teacher.algorithms import AlgoConfig, MultiObjectivePPO, Rollout, gae
from teacher.checkpoint import CheckpointError, load_checkpoint, save_checkpoint


def _toy_run(algo: str, eta: float, updates: int = 80, seed: int = 0) -> tuple[float, float]:
    """A continuing 1-D bandit: reward r = a, cost c = a + 1, threshold d = 1.5.

    The unconstrained optimum pushes the mean action to the clip (3); the constrained one
    is E[c] = mean + 1 <= 1.5, i.e. mean action 0.5. Returns (mean action, per-step cost).
    """
    torch.manual_seed(seed)
    cfg = AlgoConfig(
        algo=algo,
        gamma=0.5,
        lam=0.9,
        eta=eta,
        hidden=(16,),
        epochs=4,
        minibatches=2,
        actor_lr=3e-3,
        critic_lr=1e-2,
        init_std=0.5,
        ppo_cost_weight=0.0,
    )
    learner = MultiObjectivePPO(cfg, 2, 1, 1, np.ones(1), np.array([1.5]))
    T, N = 8, 128
    obs = torch.ones(N, 2)
    costs = []
    for _ in range(updates):
        ro = Rollout(T, N, 2, 1, 1, 1)
        for t in range(T):
            a, logp, v_r, v_c = learner.act(obs)
            a_c = a.clamp(-3, 3)
            ro.obs[t], ro.actions[t], ro.logp[t] = obs, a, logp
            ro.v_r[t], ro.v_c[t] = v_r, v_c
            ro.rewards[t] = a_c
            ro.costs[t] = a_c + 1
        ro.v_r[T], ro.v_c[T] = learner.values(obs)
        learner.update(ro)
        costs.append(float(ro.costs.mean()))
    with torch.no_grad():
        mean_a = float(learner.actor(obs[:1]))
    return mean_a, float(np.mean(costs[-20:]))


def test_comoppo_meets_constraint_that_unconstrained_violates():
    a_con, c_con = _toy_run("comoppo", eta=10.0)
    a_free, c_free = _toy_run("comoppo", eta=0.0)  # no constraint term: plain objective
    assert c_free > 2.5, (a_free, c_free)  # unconstrained drives the cost far past d=1.5
    assert c_con < 1.5 + 0.35, (a_con, c_con)  # constrained hovers at the threshold
    assert c_con > 0.5, (a_con, c_con)  # ...without giving up the objective entirely
    assert a_con < a_free - 1.0


def test_p3o_penalizes_the_violation():
    _, c_p3o = _toy_run("p3o", eta=0.0)
    _, c_free = _toy_run("comoppo", eta=0.0)
    assert c_p3o < c_free - 0.5


def test_gae_matches_hand_computation():
    g, lam = 0.9, 0.8
    rew = torch.tensor([[[1.0]], [[2.0]], [[3.0]]])  # (T=3, N=1, heads=1)
    val = torch.tensor([[[0.5]], [[1.0]], [[1.5]], [[2.0]]])
    cut = torch.tensor([[0.0], [1.0], [0.0]])  # trace ends after t=1 with boot value 4
    boot = torch.tensor([[[0.0]], [[4.0]], [[0.0]]])
    adv, ret = gae(rew, val, cut, boot, g, lam)
    d2 = 3.0 + g * 2.0 - 1.5
    d1 = 2.0 + g * 4.0 - 1.0
    d0 = 1.0 + g * 1.0 - 0.5
    expect = [d0 + g * lam * d1, d1, d2]
    assert torch.allclose(adv[:, 0, 0], torch.tensor(expect))
    assert torch.allclose(ret, adv + val[:-1])


def test_corrupt_and_mismatched_checkpoints_give_clear_errors(tmp_path: Path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(bad)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")
    other = tmp_path / "other.pt"
    torch.save({"weights": 1}, other)
    with pytest.raises(CheckpointError, match="not an s2r checkpoint"):
        load_checkpoint(other)
    st = tmp_path / "student.pt"
    save_checkpoint(
        st,
        {
            "kind": "student",
            "arch": "mlp",
            "obs_dim": 3,
            "act_dim": 1,
            "actor": {},
            "task": "go1-backflip",
        },
    )
    with pytest.raises(CheckpointError, match="expected a teacher"):
        load_checkpoint(st, kind="teacher")
    trunc = tmp_path / "trunc.pt"
    save_checkpoint(
        trunc,
        {
            "kind": "teacher",
            "arch": "mlp",
            "obs_dim": 3,
            "act_dim": 1,
            "actor": {"w": torch.zeros(100)},
            "task": "go1-backflip",
        },
    )
    trunc.write_bytes(trunc.read_bytes()[:200])
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(trunc)


def test_mismatched_weights_give_clear_error(tmp_path: Path):
    from teacher.checkpoint import build_actor
    from teacher.modules import MLPActor

    net = MLPActor(10, 12, (8,))
    p = tmp_path / "c.pt"
    save_checkpoint(
        p,
        {
            "kind": "teacher",
            "arch": "mlp",
            "obs_dim": 11,
            "act_dim": 12,
            "hidden": [8],
            "actor": net.state_dict(),
            "task": "go1-backflip",
        },
    )
    with pytest.raises(CheckpointError, match="do not match"):
        build_actor(load_checkpoint(p))


def _steps(path: Path) -> list[int]:
    with open(path, newline="") as f:
        return [int(float(r["step"])) for r in csv.DictReader(f)]


def test_kill9_then_resume_continues_the_curve(tmp_path: Path):
    out = tmp_path / "run"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    base = [
        sys.executable,
        "-m",
        "s2r.cli",
        "train-teacher",
        "--envs",
        "8",
        "--rollout",
        "8",
        "--threads",
        "1",
        "--checkpoint-every",
        "0",
        "--randomization",
        "off",
    ]
    proc = subprocess.Popen(
        base + ["--steps", "1e6", "--out", str(out)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    ckpt = out / "checkpoint.pt"
    deadline = time.time() + 120
    while time.time() < deadline:
        if ckpt.exists() and len(_steps(out / "train.csv")) >= 4:
            break
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = _steps(out / "train.csv")
    saved = load_checkpoint(ckpt, kind="teacher")["step"]
    assert saved > 0 and before
    res = subprocess.run(
        base + ["--steps", str(saved + 8 * 8 * 3), "--resume", str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    after = _steps(out / "train.csv")
    # nothing written before the last checkpoint is lost, and the counter continues from it
    assert after[: len([s for s in before if s <= saved])] == [s for s in before if s <= saved]
    assert after == sorted(after) and len(set(after)) == len(after)
    assert after[-1] == saved + 8 * 8 * 3
    assert load_checkpoint(ckpt, kind="teacher")["step"] == after[-1]


def test_backflip_foot_contact_cost_defined_only_in_jump():
    from s2r.tasks import get_task

    task = get_task("go1-backflip")
    table = task.cost_defined()
    names = [c.name for c in task.costs]
    foot = names.index("foot_contact")
    assert table[:, foot].tolist() == [st == "jump" for st in task.stages]
    assert table[:, names.index("body_contact")].all()


def _jc_rollout(stage: torch.Tensor, costs: torch.Tensor, failed: torch.Tensor) -> Rollout:
    T, N = stage.shape
    ro = Rollout(T, N, 2, 1, 1, costs.shape[-1])
    ro.stage, ro.costs, ro.failed = stage, costs, failed
    return ro


def test_jc_defined_averages_only_the_defining_stages():
    """A cost padded with d outside its stage: the released estimate stays near d whatever
    the jump does; the 'defined' one reads the jump's own mean and flags it."""
    d, gamma = 0.25, 0.99
    T, N = 10, 100
    stage = torch.zeros(T, N, dtype=torch.long)
    stage[:, :5] = 1  # 5% of the envs in the defining stage ("jump")
    costs = torch.full((T, N, 1), d)
    costs[:, :5, 0] = 0.6  # the jumps violate: 0.6 > d
    ro = _jc_rollout(stage, costs, torch.zeros(T, N, dtype=torch.bool))
    defined = np.array([[False], [True]])
    cfg = AlgoConfig(gamma=gamma, jc_estimate="defined")
    learner = MultiObjectivePPO(cfg, 2, 1, 2, np.ones(1), np.array([d]), defined)
    j = learner.estimate_jc(ro, torch.zeros(T, N, 1))
    assert float(j[0]) * (1 - gamma) == pytest.approx(0.6, rel=1e-5)
    # a batch without any step of the defining stage is not a violation
    ro0 = _jc_rollout(torch.zeros(T, N, dtype=torch.long), torch.full((T, N, 1), d), ro.failed)
    assert float(learner.estimate_jc(ro0, torch.zeros(T, N, 1))[0]) == 0.0
    # the released estimate is the batch mean of whatever lambda-returns it is given
    rel = MultiObjectivePPO(
        AlgoConfig(gamma=gamma, jc_estimate="lambda_return"), 2, 1, 2, np.ones(1), np.array([d])
    )
    ret = torch.full((T, N, 1), d / (1 - gamma)) + 0.01
    assert float(rel.estimate_jc(ro, ret)[0]) == pytest.approx(d / (1 - gamma) + 0.01)


def test_jc_defined_weighs_a_fail_step_as_one_over_one_minus_gamma():
    gamma = 0.9
    T, N = 4, 5  # 20 steps, all defined; one fail step with cost 1, the rest 0
    costs = torch.zeros(T, N, 1)
    failed = torch.zeros(T, N, dtype=torch.bool)
    costs[2, 3, 0], failed[2, 3] = 1.0, True
    ro = _jc_rollout(torch.zeros(T, N, dtype=torch.long), costs, failed)
    learner = MultiObjectivePPO(AlgoConfig(gamma=gamma), 2, 1, 1, np.ones(1), np.array([0.1]))
    per_step = float(learner.estimate_jc(ro, torch.zeros(T, N, 1))[0]) * (1 - gamma)
    assert per_step == pytest.approx(10.0 / (19 + 10), rel=1e-5)


def test_unknown_jc_estimate_is_refused():
    with pytest.raises(ValueError, match="jc_estimate"):
        MultiObjectivePPO(AlgoConfig(jc_estimate="bogus"), 2, 1, 1, np.ones(1), np.ones(1))


def test_trace_cuts_credit_stage_changes_not_fails():
    from teacher.runner import trace_cuts

    failed = np.array([False, True, False, True])
    advanced = np.array([False, False, True, True])
    rn = np.array([[1.0], [2.0], [3.0], [4.0]])
    cost = np.array([[0.5], [0.5], [0.5], [0.5]])
    cut, br, bc = trace_cuts(failed, advanced, rn, cost, 0.9, stage_credit=True)
    assert cut.tolist() == [False, True, True, True]
    assert br[:, 0] == pytest.approx([0.0, 0.0, 30.0, 0.0])  # only the clean stage change
    assert bc[:, 0] == pytest.approx([0.0, 5.0, 0.0, 5.0])  # fails charge c/(1-gamma)
    cut, br, bc = trace_cuts(failed, advanced, rn, cost, 0.9, stage_credit=False)
    assert cut.tolist() == failed.tolist() and not br.any()


def test_chain_trace_credits_a_stage_change_and_goes_on():
    from teacher.algorithms import gae
    from teacher.runner import trace_cuts

    failed = np.array([False, False, True])
    advanced = np.array([False, True, False])
    rn = np.array([[1.0], [2.0], [3.0]])  # already shifted by +1 (chain)
    cost = np.zeros((3, 1))
    cut, br, _ = trace_cuts(failed, advanced, rn, cost, 0.9, True, None, chain=True)
    assert cut.tolist() == [False, False, True]  # only the fail ends the trace
    assert br[:, 0] == pytest.approx([0.0, 20.0, 0.0])  # credit r/(1-gamma); dead state 0
    # one env, two steps: a stage change at t=0, then V(s_1) still reaches s_0's return
    rew = torch.tensor([[[2.0]], [[0.0]]])
    values = torch.tensor([[[0.0]], [[5.0]], [[7.0]]])
    cut_t = torch.tensor([[0.0], [1.0]])
    boot = torch.tensor([[[20.0]], [[0.0]]])
    _, ret = gae(rew, values, cut_t, boot, 0.9, 1.0)
    # step 0: 2 + 0.9 * 20 (the credit) + 0.9 * (return of step 1 = 0 + 0.9 * 0)
    assert float(ret[0, 0, 0]) == pytest.approx(2 + 18 + 0.9 * 0.0)
    _, ret_td = gae(rew, values, cut_t, boot, 0.9, 0.0)
    assert float(ret_td[0, 0, 0]) == pytest.approx(2 + 0.9 * (5.0 + 20.0))  # V(s_1) kept


def test_unknown_stage_trace_is_refused():
    from teacher.algorithms import AlgoConfig, MultiObjectivePPO

    with pytest.raises(ValueError, match="stage_trace"):
        MultiObjectivePPO(AlgoConfig(stage_trace="bogus"), 2, 1, 1, np.ones(1), np.ones(1))


def test_fail_bootstraps_the_dead_state_not_an_average_step():
    from teacher.algorithms import StageRewardNormalizer
    from teacher.runner import dead_state_reward, trace_cuts

    norm = StageRewardNormalizer(2, 2)
    rng = np.random.default_rng(0)
    # stage 0: positive raw rewards (height in the air) and negative ones (energy)
    norm.update(
        np.zeros(1000, dtype=np.int64), np.c_[rng.normal(2.0, 1.0, 1000), -rng.random(1000)]
    )
    dead = dead_state_reward(norm, np.array([0, 0]), clip=50.0)
    assert dead[0, 0] == pytest.approx(-2.0, abs=0.15)  # raw 0 is two std below the mean
    assert dead[0, 1] == 0.0  # a fail never pays in a term whose raw reward is negative
    assert dead_state_reward(norm, np.array([0]), clip=1.0)[0, 0] == -1.0  # clipped
    failed = np.array([True, False])
    rn = np.zeros((2, 2))
    cost = np.zeros((2, 1))
    _, br, _ = trace_cuts(failed, np.array([False, True]), rn, cost, 0.9, True, dead)
    assert br[0, 0] == pytest.approx(dead[0, 0] / 0.1) and br[0, 1] == 0.0
    _, br_mean, _ = trace_cuts(failed, np.array([False, True]), rn, cost, 0.9, True)
    assert br_mean[0].tolist() == [0.0, 0.0]  # fail_reward "mean": an average step


def test_unknown_fail_reward_is_refused():
    from teacher.algorithms import AlgoConfig, MultiObjectivePPO

    with pytest.raises(ValueError, match="fail_reward"):
        MultiObjectivePPO(AlgoConfig(fail_reward="bogus"), 2, 1, 1, np.ones(1), np.ones(1))


def test_reward_normalizer_skips_diverged_rows_and_clips():
    from teacher.algorithms import StageRewardNormalizer

    norm = StageRewardNormalizer(2, 1)
    stage = np.zeros(100, dtype=np.int64)
    r = np.random.default_rng(0).normal(0.0, 1.0, (100, 1))
    r[7] = -5e8  # a diverged simulation's step
    valid = np.ones(100, dtype=bool)
    valid[7] = False
    norm.update(stage, r, valid)
    assert abs(norm.mean[0, 0]) < 0.5 and 0.5 < np.sqrt(norm.var[0, 0]) < 1.5
    z = norm(stage, r, clip=5.0)
    assert z.min() == -5.0 and z.max() <= 5.0
    assert norm(stage, r)[7, 0] < -1e6  # unclipped without clip
    norm.reset()
    assert norm.mean[0, 0] == 0.0 and norm.var[0, 0] == 1.0


def test_preference_override_for_unknown_term_is_a_clear_error(tmp_path):
    from click.testing import CliRunner

    from s2r.cli import main

    args = ["train-teacher", "--out", str(tmp_path / "r"), "--envs", "4", "--steps", "100"]
    r = CliRunner().invoke(main, [*args, "--threads", "1", "--preference", "bogus=1"])
    assert r.exit_code == 2 and "unknown reward term" in r.output and "energy" in r.output
    r = CliRunner().invoke(main, [*args, "--preference", "energy"])
    assert r.exit_code != 0 and "TERM=WEIGHT" in r.output
    r = CliRunner().invoke(main, [*args, "--joint-damping", "-1"])
    assert r.exit_code != 0 and "joint damping must be >= 0" in r.output
    r = CliRunner().invoke(main, [*args, "--joint-damping", "soft"])
    assert r.exit_code != 0 and "neither a number nor 'menagerie'" in r.output


def test_mirror_is_an_involution_and_matches_mirrored_physics():
    import torch

    from randomization.config import load_randomization
    from s2r.env import EnvConfig, StageEnv
    from teacher.symmetry import Mirror

    env = StageEnv(EnvConfig(num_envs=2, nthread=1, start_time_max=0.0), load_randomization("off"))
    m = Mirror(env.obs_layout("teacher"), env.J)
    x = torch.randn(5, env.teacher_obs_dim)
    assert torch.equal(m.obs(m.obs(x)), x)
    a = torch.randn(5, env.J)
    assert torch.equal(m.act(m.act(a)), a)
    assert m.act(a)[0, 3] == -a[0, 0] and m.act(a)[0, 7] == a[0, 10]  # FL hip, RR thigh
    obs = env.reset_all()["teacher"]
    # both envs from the same left/right symmetric state: the default pose, at rest
    env.engine.qpos[:, 7:] = env.q0
    env.engine.qpos[:, 3:7] = [1.0, 0.0, 0.0, 0.0]
    env.engine.qpos[1, :3] = env.engine.qpos[0, :3]
    env.engine.qvel[:] = 0.0
    rng = np.random.default_rng(0)
    # env 1 gets the mirrored actions of env 0; 3 steps: the contacts of violent random
    # actions are chaotic, and the model is not exactly symmetric (its trunk CoM sits 2 mm
    # to the left), so without
    # passive damping the two drift apart by ~0.1 after 15 steps
    for _ in range(3):
        a0 = torch.as_tensor(rng.normal(0.0, 2.0, env.J), dtype=torch.float32)
        obs = env.step(torch.stack([a0, m.act(a0)]).numpy())[0]["teacher"]
    got, want = torch.as_tensor(obs[1]), m.obs(torch.as_tensor(obs[0]))
    assert torch.allclose(got, want, atol=0.05), (got - want).abs().max()
    assert (got - torch.as_tensor(obs[0])).abs().max() > 1.0  # and mirroring matters


class _SwapMirror:
    """A 2-D toy mirror: swaps the two observation and the two action components."""

    def obs(self, x: torch.Tensor) -> torch.Tensor:
        return x.flip(-1)

    def act(self, a: torch.Tensor) -> torch.Tensor:
        return a.flip(-1)


def _mirror_error_after(symmetry: float, threshold: float, updates: int = 30) -> float:
    """Mean |mu(M s) - M mu(s)| of a policy started asymmetric, after updates with zero
    rewards and costs, so the symmetry term is the only thing that moves the actor."""
    torch.manual_seed(0)
    cfg = AlgoConfig(
        hidden=(16,),
        epochs=2,
        minibatches=2,
        actor_lr=3e-3,
        target_kl=10.0,
        symmetry=symmetry,
        symmetry_threshold=threshold,
    )
    learner = MultiObjectivePPO(cfg, 2, 2, 1, np.ones(1), np.array([1.0]))
    learner.set_mirror(_SwapMirror())
    with torch.no_grad():
        learner.actor.net[-1].bias[:] = torch.tensor([1.0, -1.0])  # an asymmetric start
    T, N = 4, 64
    obs = torch.randn(N, 2)
    for _ in range(updates):
        ro = Rollout(T, N, 2, 2, 1, 1)
        for t in range(T):
            a, logp, v_r, v_c = learner.act(obs)
            ro.obs[t], ro.actions[t], ro.logp[t] = obs, a, logp
            ro.v_r[t], ro.v_c[t] = v_r, v_c
        ro.v_r[T], ro.v_c[T] = learner.values(obs)
        learner.update(ro)
    m = _SwapMirror()
    with torch.no_grad():
        return float((learner.actor(m.obs(obs)) - m.act(learner.actor(obs))).abs().mean())


def test_symmetry_hinge_acts_only_above_its_threshold():
    off = _mirror_error_after(0.0, 0.0)
    hinge = _mirror_error_after(10.0, 0.2)
    squared = _mirror_error_after(10.0, 0.0)
    assert off > 1.5  # nothing pulls an unconstrained actor toward symmetry
    assert hinge < 0.3  # the released hinge brings the error down to about its threshold
    assert squared < hinge  # the squared loss goes on below it


def test_episode_plot_draws_a_full_back_flip_turn_continuously(tmp_path):
    from s2r.compare import euler_from_rot
    from s2r.robots import GO1
    from teacher.evaluate import plot_episode

    n = 50
    theta = np.linspace(0.0, -2 * np.pi, n)  # one backward turn about body y
    c, s = np.cos(theta), np.sin(theta)
    rot = np.zeros((n, 3, 3))
    rot[:, 0, 0], rot[:, 0, 2], rot[:, 1, 1] = c, s, 1.0
    rot[:, 2, 0], rot[:, 2, 2] = -s, c
    ang = euler_from_rot(rot, turn_axis=1)
    assert np.allclose(ang[:, 1], theta, atol=1e-9)  # pitch never folds at +-pi/2
    assert np.allclose(ang[:, 0], 0.0, atol=1e-9)  # and no spurious roll
    trace = {
        "t": np.arange(n) * 0.02,
        "rot": rot,
        "height": np.full(n, 0.3),
        "stage": np.minimum(np.arange(n) // 10, 4),
        "contacts": np.zeros((n, 8), dtype=bool),
        "stages": ["stand", "sit", "jump", "air", "land"],
        "contact_names": ["foot0", "foot1", "foot2", "foot3", "base", "hip", "thigh", "calf"],
        "robot": GO1,
        "turn_axis": 1,
    }
    out = tmp_path / "fig3.png"
    plot_episode(trace, str(out))
    assert out.stat().st_size > 10_000


def test_resume_refuses_a_different_task_algo_envs_or_seed(tmp_path):
    from click.testing import CliRunner

    from s2r.cli import main

    out = str(tmp_path / "run")
    base = ["train-teacher", "--rollout", "8", "--threads", "1", "--randomization", "off"]
    r = CliRunner().invoke(main, [*base, "--envs", "8", "--steps", "64", "--out", out])
    assert r.exit_code == 0, r.output
    for flag, value in (
        ("--task", "h1-backflip"),
        ("--algo", "ppo"),
        ("--envs", "16"),
        ("--seed", "3"),
    ):
        r = CliRunner().invoke(main, [*base, flag, value, "--steps", "128", "--resume", out])
        assert r.exit_code == 2, (flag, r.output)
        assert f"is a run with {flag} " in r.output and "not " + value in r.output
    # the same values, or none, resume
    r = CliRunner().invoke(main, [*base, "--envs", "8", "--steps", "128", "--resume", out])
    assert r.exit_code == 0, r.output
    assert load_checkpoint(tmp_path / "run" / "checkpoint.pt")["step"] == 128


def test_init_from_branches_a_new_run_with_another_algo_and_seed(tmp_path):
    from click.testing import CliRunner

    from s2r.cli import main

    base_dir, branch = str(tmp_path / "base"), tmp_path / "branch"
    args = ["train-teacher", "--rollout", "8", "--threads", "1", "--randomization", "off"]
    r = CliRunner().invoke(main, [*args, "--envs", "8", "--steps", "128", "--out", base_dir])
    assert r.exit_code == 0, r.output
    base = load_checkpoint(tmp_path / "base" / "checkpoint.pt")
    r = CliRunner().invoke(
        main,
        [*args, "--init-from", base_dir + "/checkpoint.pt", "--algo", "p3o", "--seed", "5"]
        + ["--symmetry", "10", "--steps", "192", "--out", str(branch)],
    )
    assert r.exit_code == 0, r.output
    ck = load_checkpoint(branch / "checkpoint.pt")
    assert ck["algo_cfg"]["algo"] == "p3o" and ck["algo_cfg"]["symmetry"] == 10
    assert ck["env"]["seed"] == 5 and ck["env"]["num_envs"] == 8
    assert ck["step"] == 192 and ck["update"] == base["update"] + 1
    # the branch's curve starts after the branch point; the base run is untouched
    assert _steps(branch / "train.csv") == [192]
    assert json.loads((branch / "config.json").read_text())["init_from"]["step"] == 128
    assert load_checkpoint(tmp_path / "base" / "checkpoint.pt")["step"] == 128
    # a second branch into the same directory is refused
    r = CliRunner().invoke(
        main, [*args, "--init-from", base_dir, "--steps", "256", "--out", str(branch)]
    )
    assert r.exit_code == 2 and "already holds a run" in r.output
