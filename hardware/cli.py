"""`s2r deploy` and `s2r fake-robot`. Added to the `s2r` group by s2r/cli.py."""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

import click

DEFAULT_POLICY = "exported/go1-backflip-student.onnx"


def _opts(pairs: tuple[str, ...]) -> dict[str, str]:
    from .driver import parse_options

    try:
        return parse_options(pairs)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="-o/--option") from None


@click.command("deploy")
@click.option("--robot", default="go1", show_default=True, type=click.Choice(["go1"]))
@click.option(
    "--backend",
    default="mock",
    show_default=True,
    type=click.Choice(["mock", "udp", "can"]),
    help="Driver backend.",
)
@click.option(
    "--policy",
    "policy_path",
    default=DEFAULT_POLICY,
    show_default=True,
    help="Exported ONNX policy (its contract is read from the file).",
)
@click.option("--duration", default=10.0, show_default=True, help="Seconds of policy control.")
@click.option(
    "--log", "log_dir", default=None, help="Log directory [default: deploy_logs/<backend>-<time>]."
)
@click.option(
    "-o",
    "--option",
    "options",
    multiple=True,
    metavar="KEY=VALUE",
    help="Backend option, repeatable (e.g. -o robot_ip=127.0.0.1 -o friction=0.6).",
)
@click.option("--task", default=None, help="Task name [default: the policy's].")
@click.option(
    "--trigger-after",
    default=2.0,
    show_default=True,
    help="Trigger the skill this many seconds after the policy starts (<0: remote only).",
)
@click.option(
    "--trigger-button",
    default="A",
    show_default=True,
    help="Remote button(s) that trigger, e.g. A or L1+A ('' for none).",
)
@click.option(
    "--guard-window",
    default=None,
    type=float,
    help="Seconds after the trigger without the orientation guard [default: task's].",
)
@click.option("--damping-s", default=0.2, show_default=True, help="Damping before the stand-up.")
@click.option("--standup-ticks", default=400, show_default=True, help="Stand-up ramp ticks.")
@click.option("--settle-s", default=0.5, show_default=True, help="Standing before the policy.")
@click.option("--exit-damping-s", default=0.5, show_default=True, help="Damping before exit.")
@click.option("--state-timeout", default=0.010, show_default=True, help="Stale state watchdog, s.")
@click.option("--policy-timeout", default=0.040, show_default=True, help="Late policy watchdog, s.")
@click.option(
    "--power-limit",
    default=2000.0,
    show_default=True,
    help="W of sum |tau_est dq| tolerated for 5 ticks.",
)
@click.option("--estop-button", default="B", show_default=True, help="Remote e-stop button(s).")
@click.option("--damping-kd", default=3.0, show_default=True, help="Kd of damping mode.")
@click.option(
    "--i-am-next-to-a-real-robot",
    "real",
    is_flag=True,
    help="Required for a backend that can move a real robot (not loopback/virtual).",
)
@click.option(
    "--priority",
    default="auto",
    show_default=True,
    type=click.Choice(["auto", "off"]),
    help="auto: SCHED_FIFO for the loop thread when permitted (else nice -10).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON too.")
def deploy_cmd(
    robot,
    backend,
    policy_path,
    duration,
    log_dir,
    options,
    task,
    trigger_after,
    trigger_button,
    guard_window,
    damping_s,
    standup_ticks,
    settle_s,
    exit_damping_s,
    state_timeout,
    policy_timeout,
    power_limit,
    estop_button,
    damping_kd,
    real,
    priority,
    as_json,
) -> None:
    """Run an exported policy on a robot: mock (simulated), udp (Go1 SDK protocol) or can.

    Damping, then a stand-up ramp to the default pose, then the policy at its contract's rate
    with the 500 Hz driver loop behind the safety layer; damping at the end, on an e-stop
    (remote button, Ctrl-C, SIGTERM) or on any fault. Prints the loop timing at the end.
    """
    from s2r.contract import ContractError
    from s2r.robots import get_robot

    from .driver import DriverError, make_driver
    from .loop import ControlLoop, LoopConfig, summary
    from .policy import load_policy
    from .safety import SafeDriver, SafetyConfig

    spec = get_robot(robot)
    if not Path(policy_path).is_file():
        raise click.ClickException(
            f"policy {policy_path} not found: export one with `s2r export onnx` or pass --policy"
        )
    try:
        policy = load_policy(policy_path, robot)
    except ContractError as e:
        raise click.ClickException(str(e)) from None
    try:
        driver = make_driver(backend, spec, **_opts(options))
    except (ValueError, TypeError) as e:
        raise click.ClickException(str(e)) from None
    scfg = SafetyConfig(
        damping_kd=damping_kd,
        standup_ticks=standup_ticks,
        state_timeout=state_timeout,
        power_limit=power_limit,
        estop_buttons=estop_button,
    )
    lcfg = LoopConfig(
        duration=duration,
        damping_s=damping_s,
        settle_s=settle_s,
        exit_damping_s=exit_damping_s,
        trigger_after=None if trigger_after < 0 else trigger_after,
        trigger_button=trigger_button,
        guard_window=guard_window,
        policy_timeout=policy_timeout,
        priority=priority,
    )
    log_dir = log_dir or f"deploy_logs/{backend}-{time.strftime('%Y%m%d-%H%M%S')}"
    try:
        safe = SafeDriver(driver, spec, scfg, allow_real=real)
        loop = ControlLoop(safe, policy, spec, lcfg, log_dir=log_dir, task=task, backend=backend)
        res = loop.run()
    except (DriverError, ContractError, OSError) as e:
        raise click.ClickException(str(e)) from None
    click.echo(summary(res))
    if as_json:
        click.echo(
            json.dumps(
                {
                    "reason": res.reason,
                    "detail": res.detail,
                    "faults": res.faults,
                    "timing": res.timing,
                    "time_to_damping_s": res.time_to_damping,
                    "counters": res.counters,
                    "log": res.log_dir,
                }
            )
        )
    sys.exit(res.exit_code)


@click.command("fake-robot")
@click.option("--protocol", default="udp", show_default=True, type=click.Choice(["udp", "can"]))
@click.option("--port", default=8007, show_default=True, help="UDP port (0: any free).")
@click.option("--host", default="127.0.0.1", show_default=True, help="Loopback address only.")
@click.option(
    "--can-interface",
    default="socketcan",
    show_default=True,
    help="python-can interface for --protocol can (e.g. socketcan on vcan0).",
)
@click.option("--channel", default="vcan0", show_default=True, help="CAN channel.")
@click.option(
    "-o",
    "--option",
    "options",
    multiple=True,
    metavar="KEY=VALUE",
    help="Mock robot option, repeatable (friction, added_mass, faults, ...).",
)
@click.option("--duration", default=None, type=float, help="Seconds to serve [default: forever].")
def fake_robot_cmd(protocol, port, host, can_interface, channel, options, duration) -> None:
    """Serve the mock Go1 over the real protocol: UDP on loopback, or an MIT motor bus on CAN.

    Lockstep: the physics steps once per command received. Stop with Ctrl-C or SIGTERM.
    """
    from s2r.robots import GO1

    from .driver import make_config
    from .mock import MockDriver

    try:
        cfg = make_config(MockDriver, _opts(options))
    except (ValueError, TypeError) as e:
        raise click.ClickException(str(e)) from None
    if protocol == "udp":
        from .fake_robot import FakeUdpRobot

        try:
            server = FakeUdpRobot(GO1, port, cfg, host=host)
        except (ValueError, OSError) as e:
            raise click.ClickException(str(e)) from None
        where = f"udp {host}:{server.port}"
    else:
        from .fake_can import FakeMotorBus

        if can_interface == "virtual":
            click.echo("note: the virtual interface only reaches buses of this same process")
        server = FakeMotorBus(GO1, channel=channel, interface=can_interface, cfg=cfg)
        where = f"can {can_interface}:{channel}"

    def stop(signum, frame):  # noqa: ARG001
        server._stop.set()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    click.echo(f"fake Go1 listening on {where}", nl=True)
    sys.stdout.flush()
    if protocol == "udp":
        from .timing import Priority

        Priority("auto", 45).raise_()  # answer like a robot's real-time controller would
        server.serve(duration)
        server.sock.close()
        counters = server.counters()
    else:
        server.start()
        end = None if duration is None else time.perf_counter() + duration
        while not server._stop.is_set() and (end is None or time.perf_counter() < end):
            time.sleep(0.05)
        server.stop()
        counters = dict(server.frames)
    click.echo("fake robot stopped: " + json.dumps(counters))


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def main() -> None:
    """The deploy commands alone (`python -m hardware.cli`): no trainer imports, no torch."""


main.add_command(deploy_cmd)
main.add_command(fake_robot_cmd)

if __name__ == "__main__":  # pragma: no cover
    main()
