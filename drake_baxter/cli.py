"""The ``drake-baxter`` command line: one subcommand per job, each a thin layer over a module."""

from __future__ import annotations

import argparse
import sys

from drake_baxter.errors import DrakeBaxterError


def _info(args: argparse.Namespace) -> int:
    from importlib.metadata import version

    import numpy as np
    from pydrake.multibody.plant import MultibodyPlant

    from drake_baxter import baxter_spec as spec
    from drake_baxter.model import add_baxter, models_dir

    plant = MultibodyPlant(0.0)
    instances = add_baxter(plant)
    plant.Finalize()
    print(f"drake-baxter model: {models_dir()}")
    print(f"Drake {version('drake')}")
    print(f"model instances: {', '.join(plant.GetModelInstanceName(i) for i in (instances.torso, *instances.arms.values()))}")
    print(f"{'joint':<12} {'lower [rad]':>12} {'upper [rad]':>12} {'lower [deg]':>12} {'upper [deg]':>12}"
          f" {'speed [rad/s]':>14} {'effort [N m]':>13}")
    for side in spec.SIDES:
        for name in spec.arm_joint_names(side):
            joint = plant.GetJointByName(name)
            lo, hi = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
            effort = plant.GetJointActuatorByName(f"{name}_motor").effort_limit()
            print(f"{name:<12} {lo:>12.5f} {hi:>12.5f} {np.degrees(lo):>12.3f} {np.degrees(hi):>12.3f}"
                  f" {joint.velocity_upper_limits()[0]:>14.2f} {effort:>13.1f}")
    head = plant.GetJointByName("head_pan")
    print(f"{'head_pan':<12} {head.position_lower_limits()[0]:>12.5f} {head.position_upper_limits()[0]:>12.5f}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="drake-baxter", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    info = commands.add_parser("info", help="print the model, its joints with limits, and the Drake version")
    info.set_defaults(run=_info)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except DrakeBaxterError as error:
        print(f"drake-baxter {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
