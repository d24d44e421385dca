"""The hardware layer: one Driver interface, backends chosen by name, a safety layer, the
deploy control loop and its log. Nothing here imports torch, teacher/ or student/.

  driver.py      Driver interface and backend registry (make_driver('mock' | 'udp' | 'can'))
  types.py       RobotState, JointCommand, sentinels, remote buttons
  mock.py        in-process simulated Go1 (sim.py: MuJoCo; faults.py: scheduled faults)
  udp.py         Go1 low-level UDP protocol (go1_wire.py: LowCmd/LowState, CRC)
  canbus.py      MIT-protocol motors over python-can (mit.py: frames; imu.py: IMU sources)
  fake_robot.py  the mock served over UDP; fake_can.py: a fake MIT motor bus
  safety.py      SafeDriver: damping, stand-up, clamps, watchdogs, guards, e-stop
  loop.py        the 500 Hz / 50 Hz deploy loop (observation.py, policy.py, timing.py)
  log.py         deployment log writer and read_log
  cli.py         `s2r deploy`, `s2r fake-robot`
"""
