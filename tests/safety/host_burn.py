"""A host process for the host-kill test: the torch controller on the simulator with the torch on a
flamectl-tcu unit (the emulator's pty), burning with ``--inject host-kill``-style self-SIGKILL.

Usage: python host_burn.py CONFIG EVENTS_JSONL [FAULT]
"""

from __future__ import annotations

import sys

from flamectl.config import load_config
from flamectl.hardware.registry import open_robot
from flamectl.hardware.sim import mounts
from flamectl.io.events import EventLog
from flamectl.safety import TorchController, install_signal_handlers
from flamectl.safety.faults import FaultInjector, parse_faults


def main() -> None:
    cfg = load_config(sys.argv[1])
    fault = sys.argv[3] if len(sys.argv) > 3 else "host-kill"
    robot = open_robot(cfg, seed=2)
    robot.arm.move_joints(mounts.capture_pose_q())
    T = robot.arm.forward_kinematics()
    events = EventLog(sys.argv[2], robot.clock.now)
    with TorchController.from_config(robot, cfg, events) as c, install_signal_handlers(c):
        inj = FaultInjector(
            parse_faults([fault]),
            events,
            robot.clock,
            world=robot.sim,
            torch_backend=cfg.torch.backend,
        )
        inj.start()
        inj.attach(c)
        c.arm(T)
        print("burning", flush=True)
        c.burn(8.0)
    robot.close()


if __name__ == "__main__":
    main()
