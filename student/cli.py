"""`s2r distill`."""

from __future__ import annotations

import json
import sys

import click


@click.command("distill")
@click.option(
    "--teacher",
    "teacher_path",
    type=click.Path(),
    default=None,
    help="Teacher checkpoint file or run directory (not needed with --resume).",
)
@click.option("--steps", default=int(3e7), type=float, show_default=True, help="Env steps.")
@click.option("--envs", default=1024, show_default=True)
@click.option("--out", type=click.Path(file_okay=False), default=None, help="Run directory.")
@click.option(
    "--resume",
    "resume_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="Continue a killed distillation from DIR/checkpoint.pt.",
)
@click.option(
    "--arch",
    type=click.Choice(["mlp", "gru"]),
    default="mlp",
    show_default=True,
    help="Student network: MLP over the 10-frame history (paper) or GRU.",
)
@click.option(
    "--warmup",
    default=int(1e7),
    type=float,
    show_default=True,
    help="Env steps where only the teacher acts (released: 1e7).",
)
@click.option(
    "--interval",
    default=int(1e5),
    type=float,
    show_default=True,
    help="Alternation block of teacher/student actions, env steps (released: 1e5).",
)
@click.option(
    "--update-every",
    default=int(1e5),
    type=float,
    show_default=True,
    help="Env steps between student updates.",
)
@click.option("--iterations", default=100, show_default=True, help="Gradient steps per update.")
@click.option("--batch", default=10_000, show_default=True)
@click.option(
    "--randomization",
    default="wtw",
    show_default=True,
    help="Preset (wtw, off, wide) or JSON file; on by default.",
)
@click.option("--seed", default=0, show_default=True)
@click.option("--threads", default=2, show_default=True)
def distill_cmd(
    teacher_path,
    steps,
    envs,
    out,
    resume_dir,
    arch,
    warmup,
    interval,
    update_every,
    iterations,
    batch,
    randomization,
    seed,
    threads,
) -> None:
    """Distill a privileged teacher into a proprioceptive student (alternating-action DAgger).

    Teacher and student act in alternating blocks of --interval env steps after a
    teacher-only --warmup; every visited state is labelled with the teacher's action.
    """
    from randomization.config import RandomizationError, load_randomization
    from student.distill import DistillConfig, distill
    from teacher.checkpoint import CheckpointError

    if resume_dir is None and (teacher_path is None or out is None):
        raise click.UsageError("give --teacher and --out, or --resume DIR")
    try:
        rand = load_randomization(randomization)
    except RandomizationError as e:
        raise click.BadParameter(str(e), param_hint="--randomization") from None
    dcfg = DistillConfig(
        arch=arch,
        warmup_steps=int(warmup),
        block_steps=int(interval),
        update_every=int(update_every),
        iterations=iterations,
        batch_size=batch,
    )
    try:
        res = distill(
            teacher_path,
            resume_dir or out,
            int(steps),
            envs,
            dcfg,
            rand,
            seed,
            resume=resume_dir is not None,
            torch_threads=threads,
            nthread=threads,
        )
    except CheckpointError as e:
        click.echo(f"error: {e}", err=True)
        sys.exit(2)
    click.echo(json.dumps(res))
