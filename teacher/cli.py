"""`s2r train-teacher` and `s2r eval`."""

from __future__ import annotations

import json
import sys

import click


def _parse_damping(text: str) -> float | None:
    """'menagerie' -> None (keep the model's), else a non-negative float."""
    if text.strip().lower() == "menagerie":
        return None
    try:
        value = float(text)
    except ValueError:
        raise click.BadParameter(f"{text!r} is neither a number nor 'menagerie'") from None
    if not value >= 0.0:
        raise click.BadParameter(f"joint damping must be >= 0, got {text!r}")
    return value


def _parse_preferences(items: tuple[str, ...]) -> dict[str, float]:
    """TERM=W pairs of --preference as a dict; a malformed or negative weight is refused."""
    pref = {}
    for item in items:
        name, _, val = item.partition("=")
        try:
            w = float(val)
        except ValueError:
            w = float("nan")
        if not w >= 0:  # also refuses nan
            msg = f"{item!r}: expected TERM=WEIGHT with WEIGHT >= 0"
            raise click.BadParameter(msg, param_hint="--preference")
        pref[name.strip()] = w
    return pref


@click.command("train-teacher")
@click.option("--task", default="go1-backflip", show_default=True, help="Task (s2r tasks).")
@click.option(
    "--algo",
    type=click.Choice(["comoppo", "ppo", "p3o"]),
    default="comoppo",
    show_default=True,
    help="CoMOPPO, or the paper's PPO / P3O baselines.",
)
@click.option("--envs", default=1024, show_default=True, help="Parallel environments.")
@click.option(
    "--steps",
    default=int(1e8),
    show_default=True,
    type=float,
    help="Total env steps (1e8 is the paper's back-flip budget).",
)
@click.option("--rollout", default=24, show_default=True, help="Steps per env per update.")
@click.option("--seed", default=0, show_default=True)
@click.option(
    "--out",
    type=click.Path(file_okay=False),
    default=None,
    help="Run directory (required unless --resume).",
)
@click.option(
    "--resume",
    "resume_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="Continue a killed run from DIR/checkpoint.pt (optimizer, normalizers, RNG, "
    "step count); --out defaults to DIR.",
)
@click.option(
    "--init-from",
    type=click.Path(),
    default=None,
    help="Branch a new run (--out) from another run's checkpoint: its networks, normalizers, "
    "optimizers, physics and step counter, with this command's --algo, --seed and the "
    "options given (e.g. PPO and P3O from the same CoMOPPO policy).",
)
@click.option(
    "--randomization",
    default=None,
    help="Preset (wtw, off, wide) or JSON file (default wtw; with --resume it replaces the "
    "run's, e.g. a curriculum that trains on nominal physics first, then on wtw).",
)
@click.option(
    "--released-hparams",
    is_flag=True,
    help="Use the released code's CoMOPPO hyper-parameters (SPEC §3).",
)
@click.option(
    "--stage-credit/--no-stage-credit",
    default=None,
    help="Credit r/(1-gamma) and cut the reward trace at stage changes (default on; "
    "given with --resume it overrides the run's setting).",
)
@click.option(
    "--eta",
    default=None,
    type=float,
    help="CoMOPPO constraint ratio (default 10, as released; with --resume it "
    "overrides the run's value).",
)
@click.option(
    "--jc-estimate",
    type=click.Choice(["defined", "lambda_return"]),
    default=None,
    help="How J_C is estimated: per-step mean over the stages that define each cost "
    "(default) or the released batch mean of the cost lambda-return (with --resume it "
    "overrides the run's setting).",
)
@click.option(
    "--contact",
    default=None,
    type=click.Choice(["elliptic", "fast", "menagerie"]),
    help="Contact model preset (docs/simulator.md; default elliptic); with --resume it replaces "
    "the run's.",
)
@click.option(
    "--joint-damping",
    default=None,
    help="Passive joint damping of the model in N m s/rad (default 0: the paper's PD law "
    "alone), or 'menagerie' for the Menagerie's (hip 1, thigh/calf 2); with --resume it "
    "replaces the run's physics.",
)
@click.option(
    "--start-time-max",
    default=None,
    type=click.FloatRange(min=0.0),
    help="Training curriculum: cap the task's start_time wait at this many seconds (SPEC: "
    "U[0, 5] s for the back-flip) so more of each batch is in the later stages; eval and "
    "distill always use the task's range (with --resume it overrides the run's).",
)
@click.option(
    "--symmetry",
    default=None,
    type=click.FloatRange(min=0.0),
    help="Weight of the left/right mirror loss on the actor (Go1, tasks symmetric about "
    "the sagittal plane such as the back-flip; default 0 off; with --resume it overrides).",
)
@click.option(
    "--symmetry-threshold",
    default=None,
    type=click.FloatRange(min=0.0),
    help="0 (default): the mirror loss is --symmetry x mean squared error. > 0: the released "
    "code's constraint, --symmetry x mean |error| added only while that mean exceeds this "
    "threshold (released: --symmetry 10 --symmetry-threshold 0.2; normalized action units).",
)
@click.option(
    "--epochs",
    default=None,
    type=click.IntRange(min=1),
    help="PPO epochs per update (default 2; more reuse each sample, at the cost of throughput; "
    "with --resume it overrides the run's value).",
)
@click.option(
    "--stage-trace",
    type=click.Choice(["chain", "cut"]),
    default=None,
    help="chain (default, the released code): a stage change credits r/(1-gamma) and the "
    "reward trace goes on, so a stage sees the stages it leads to, and a fail is one std "
    "below every stage's mean per step; cut (sessions 1-3): the trace ends at a stage "
    "change and a fail bootstraps --fail-reward (with --resume it overrides the run's).",
)
@click.option(
    "--fail-reward",
    type=click.Choice(["raw_zero", "mean"]),
    default=None,
    help="Reward value of a fail: raw_zero (default; the dead state earns raw reward 0, "
    "so a fail costs the stage's positive terms) or mean (an average step; with --resume it "
    "overrides the run's setting).",
)
@click.option(
    "--preference",
    "preferences",
    multiple=True,
    metavar="TERM=W",
    help="Replace a reward term's preference, repeatable (e.g. energy=0.1); with --resume "
    "it overrides the run's.",
)
@click.option(
    "--reward-clip",
    default=None,
    type=float,
    help="Clip normalized rewards to +-this (default 5; 0 off; with --resume it overrides).",
)
@click.option(
    "--reset-reward-norm",
    is_flag=True,
    help="With --resume: forget the run's per-stage reward statistics.",
)
@click.option("--threads", default=2, show_default=True, help="MuJoCo and torch threads.")
@click.option("--checkpoint-every", default=120.0, show_default=True, help="Seconds.")
@click.option("--stop-after", default=None, type=float, help="Stop after this many seconds.")
def train_teacher_cmd(
    task,
    algo,
    envs,
    steps,
    rollout,
    seed,
    out,
    resume_dir,
    init_from,
    randomization,
    released_hparams,
    stage_credit,
    eta,
    jc_estimate,
    start_time_max,
    joint_damping,
    contact,
    symmetry,
    symmetry_threshold,
    epochs,
    stage_trace,
    fail_reward,
    preferences,
    reward_clip,
    reset_reward_norm,
    threads,
    checkpoint_every,
    stop_after,
) -> None:
    """Train a stage-wise teacher with CoMOPPO (or PPO/P3O) on batched MuJoCo envs.

    Logs go to OUT/train.csv and OUT/tb (TensorBoard); OUT/checkpoint.pt is written
    atomically every --checkpoint-every seconds and at the end.
    """
    from randomization.config import RandomizationError, load_randomization
    from s2r.env import EnvConfig
    from teacher.algorithms import AlgoConfig
    from teacher.runner import TrainConfigError, train_teacher

    if out is None and resume_dir is None:
        raise click.UsageError("give --out DIR for a new run or --resume DIR")
    if init_from is not None and (resume_dir is not None or out is None):
        raise click.UsageError("--init-from starts a new run: give --out DIR, not --resume")

    try:
        rand = load_randomization(randomization or "wtw")
    except RandomizationError as e:
        raise click.BadParameter(str(e), param_hint="--randomization") from None
    acfg = AlgoConfig.released(algo) if released_hparams else AlgoConfig(algo=algo)
    # settings given on the command line; with --resume they replace the run's
    given = {
        "stage_credit": stage_credit,
        "eta": eta,
        "jc_estimate": jc_estimate,
        "fail_reward": fail_reward,
        "epochs": epochs,
        "symmetry": symmetry,
        "symmetry_threshold": symmetry_threshold,
        "reward_clip": reward_clip,
        "stage_trace": stage_trace,
    }
    overrides = {k: v for k, v in given.items() if v is not None}
    if preferences:
        overrides["preference_overrides"] = _parse_preferences(preferences)
    for k, v in overrides.items():
        setattr(acfg, k, v)
    if reset_reward_norm and resume_dir is None:
        raise click.UsageError("--reset-reward-norm needs --resume")
    env_overrides = {} if start_time_max is None else {"start_time_max": start_time_max}
    ctx = click.get_current_context()
    explicit = {  # options typed on the command line, not defaults
        n
        for n in ("task", "algo", "envs", "seed", "threads")
        if ctx.get_parameter_source(n) == click.core.ParameterSource.COMMANDLINE
    }
    # what a run is: with --resume, given ones must match the checkpoint's (else a clear error)
    resume_expect = {
        flag: value
        for flag, value in (("task", task), ("algo", algo), ("envs", envs), ("seed", seed))
        if flag in explicit
    }
    if joint_damping is not None:
        env_overrides["joint_damping"] = _parse_damping(joint_damping)
    if contact is not None:
        env_overrides["contact"] = contact
    ecfg = EnvConfig(task=task, num_envs=envs, nthread=threads, seed=seed, **env_overrides)
    from teacher.checkpoint import CheckpointError

    try:
        res = train_teacher(
            resume_dir or out,
            ecfg,
            acfg,
            rand,
            int(steps),
            rollout,
            checkpoint_every,
            resume=resume_dir is not None,
            torch_threads=threads,
            stop_after_s=stop_after,
            resume_overrides=overrides,
            # --threads given with --resume sets the resumed run's MuJoCo threads too
            resume_env_overrides={
                **env_overrides,
                **({"nthread": threads} if "threads" in explicit else {}),
                **({"num_envs": envs} if init_from and "envs" in explicit else {}),
            },
            resume_expect=resume_expect,
            init_from=init_from,
            reset_reward_norm=reset_reward_norm,
            resume_randomization=rand if randomization is not None else None,
        )
    except (CheckpointError, TrainConfigError) as e:
        click.echo(f"error: {e}", err=True)
        sys.exit(2)
    click.echo(json.dumps(res))


@click.command("eval")
@click.option("--checkpoint", required=True, type=click.Path(), help="Checkpoint file or dir.")
@click.option("--episodes", default=100, show_default=True)
@click.option("--envs", default=None, type=int, help="Parallel envs (default: episodes).")
@click.option(
    "--randomization",
    default="wtw",
    show_default=True,
    help="Preset (wtw, off, wide) or JSON file.",
)
@click.option("--seed", default=1, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option(
    "--out",
    "out_json",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also write the JSON here.",
)
@click.option(
    "--video",
    type=click.Path(dir_okay=False),
    default=None,
    help="Render one episode to MP4 (MUJOCO_GL=osmesa on a machine without GPU).",
)
@click.option(
    "--plot",
    type=click.Path(dir_okay=False),
    default=None,
    help="Draw the paper's Fig. 3 for one episode (height, roll/pitch, contacts).",
)
def eval_cmd(
    checkpoint, episodes, envs, randomization, seed, as_json, out_json, video, plot
) -> None:
    """Evaluate a teacher or student: success rate, stage fractions, constraints, returns."""
    from randomization.config import RandomizationError, load_randomization
    from teacher.checkpoint import CheckpointError
    from teacher.evaluate import evaluate

    try:
        rand = load_randomization(randomization)
        res = evaluate(checkpoint, episodes, rand, seed=seed, num_envs=envs, video=video, plot=plot)
    except (CheckpointError, RandomizationError) as e:
        click.echo(f"error: {e}", err=True)
        sys.exit(2)
    res["randomization"] = randomization
    if out_json:
        from pathlib import Path

        Path(out_json).write_text(json.dumps(res, indent=1))
    if as_json:
        click.echo(json.dumps(res))
    else:
        click.echo(json.dumps(res, indent=1))


@click.command("plot-training")
@click.option(
    "--run",
    "runs",
    multiple=True,
    required=True,
    help="LABEL=DIR of a training run; repeat a label for seeds (e.g. comoppo=runs/a).",
)
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="PNG to write.")
@click.option(
    "--max-steps",
    type=float,
    default=None,
    help="Cut every curve at this many env steps (e.g. a longer reference run beside shorter "
    "ones); default: each label's shortest run.",
)
@click.option(
    "--min-steps",
    type=float,
    default=None,
    help="Start every curve at this many env steps (default: where each label's runs start).",
)
def plot_training_cmd(runs, out, max_steps, min_steps) -> None:
    """Stage fractions and success over training (the paper's Fig. 5), mean and spread."""
    from teacher.plots import plot_training

    groups: dict[str, list[str]] = {}
    for spec in runs:
        if "=" not in spec:
            raise click.BadParameter(f"{spec!r}: expected LABEL=DIR", param_hint="--run")
        label, path = spec.split("=", 1)
        groups.setdefault(label, []).append(path)
    summary = plot_training(groups, out, max_steps=max_steps, min_steps=min_steps)
    click.echo(json.dumps(summary, indent=1))
