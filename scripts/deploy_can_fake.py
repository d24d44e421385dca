"""Run `s2r deploy --backend can` against the fake MIT motor bus on python-can's virtual bus.

The virtual interface only reaches buses of the same process, so the fake bus (twelve MIT
motors driven by the mock simulation, and its IMU) runs here in a thread and the deploy command
is invoked in-process. Usage:

    python scripts/deploy_can_fake.py [FAKE-ROBOT -o OPTIONS ...] -- [s2r deploy OPTIONS ...]

e.g. python scripts/deploy_can_fake.py -o friction=0.8 -- \
         --policy exported/go1-backflip-student.onnx --duration 6 --log runs/deploy-can
"""

from __future__ import annotations

import sys
import time

from hardware.cli import _opts, main
from hardware.driver import make_config
from hardware.fake_can import FakeMotorBus
from hardware.mock import MockDriver
from s2r.robots import GO1

CHANNEL = "s2r-fake-can"


def run(argv: list[str]) -> int:
    if "--" in argv:
        k = argv.index("--")
        fake_args, deploy_args = argv[:k], argv[k + 1 :]
    else:
        fake_args, deploy_args = [], argv
    opts = [fake_args[i + 1] for i, a in enumerate(fake_args) if a in ("-o", "--option")]
    bus = FakeMotorBus(GO1, channel=CHANNEL, cfg=make_config(MockDriver, _opts(opts))).start()
    try:
        args = ["deploy", "--backend", "can", *deploy_args]
        args += ["-o", "interface=virtual", "-o", f"channel={CHANNEL}"]
        args += ["-o", f"imu=fake:{CHANNEL}"]
        try:
            main.main(args, standalone_mode=False)
        except SystemExit as e:
            return int(e.code or 0)
    finally:
        # let the bus thread answer the last frames (damping, exit motor mode) before stopping
        t_end = time.monotonic() + 1.0
        while bus.frames["exit"] < bus.frames["enter"] and time.monotonic() < t_end:
            time.sleep(0.01)
        bus.stop()
        print("fake motor bus frames: " + str(bus.frames))
    return 0


if __name__ == "__main__":
    sys.exit(run(sys.argv[1:]))
