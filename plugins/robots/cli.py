"""``sparsectl robot urdf NAME [--out FILE]``: write a robot's generated URDF for other tools;
``sparsectl robot joints NAME [--json]``: what the robot offers a planner (joint names and limits,
named postures, capabilities).

Registered through the ``sparsectl.commands`` entry-point group (see :mod:`sparsectl.cli`).
The URDF is the one the PyBullet plugin loads; it uses primitive shapes only. Passive joints
are plain joints in the file: their couplings are listed in a comment, as URDF mimic joints are
not understood by PyBullet.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

__all__ = ["describe", "register", "urdf_text"]


def _robot(name: str, config: dict[str, Any] | None = None) -> Any:
    """The installed robot plugin ``name``, built (not opened) from its default config."""
    from sparsectl.errors import UserError
    from sparsectl.registry import registry

    group = "sparsectl.robots"
    names = registry.names(group)
    if name not in names:
        raise UserError(f"robot {name!r} is not one of {', '.join(names) or '(none installed)'}")
    return registry.get(group, name)(config or {})


def describe(name: str) -> dict[str, Any]:
    """Joint names with limits, named postures, hand link and capabilities of robot ``name``."""
    from sparsectl.capabilities import CAPABILITIES, missing_members

    robot = _robot(name)
    limits = robot.joint_limits
    return {
        "robot": name,
        "joints": [
            {"name": j, "lower": float(lo), "upper": float(hi)}
            for j, (lo, hi) in zip(robot.joint_names, limits, strict=True)
        ],
        "postures": robot.postures,
        "hand_link": getattr(type(robot), "hand_link", None) or None,
        "capabilities": [c for c in CAPABILITIES if not missing_members(type(robot), c)],
    }


def urdf_text(name: str, config: dict[str, Any] | None = None) -> str:
    """The URDF of the installed robot plugin ``name`` (its default config unless given)."""
    from sparsectl.errors import UserError

    robot = _robot(name, config)
    urdf = getattr(robot, "urdf", None)
    if urdf is None:
        raise UserError(f"robot {name!r} does not generate a URDF")
    text = str(urdf())
    model = getattr(robot, "model", None)
    couplings = getattr(model, "couplings", [])
    if couplings:
        lines = "".join(f"\n  {c.follower} = {c.ratio:g} * {c.leader}" for c in couplings)
        text = text.replace("<robot ", f"<!-- coupled joints:{lines}\n-->\n<robot ", 1)
    return text


def _run(args: argparse.Namespace) -> int:
    text = urdf_text(args.name)
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


def _joints(args: argparse.Namespace) -> int:
    import json

    info = describe(args.name)
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"{info['robot']}: {len(info['joints'])} joints (rad or m)")
    for j in info["joints"]:
        print(f"  {j['name']:<22} [{j['lower']:+.4f}, {j['upper']:+.4f}]")
    for pname, joints in info["postures"].items():
        print(f"posture {pname}: " + ", ".join(f"{k}={v:g}" for k, v in joints.items()))
    if info["hand_link"]:
        print(f"hand link: {info['hand_link']}")
    print("capabilities: " + (", ".join(info["capabilities"]) or "none"))
    return 0


def register(subparsers: Any) -> None:
    """Add ``robot urdf`` and ``robot joints`` to the ``sparsectl`` command."""
    robot = subparsers.add_parser("robot", help="robot models: URDFs, joints and postures")
    sub = robot.add_subparsers(dest="robot_command", required=True)
    j = sub.add_parser("joints", help="joint names and limits, postures, capabilities")
    j.add_argument("name", help="robot plugin name (e.g. dlr-hit-hand, aubo-i5, bionic-arm)")
    j.add_argument("--json", action="store_true", help="machine-readable")
    j.set_defaults(func=_joints)
    p = sub.add_parser("urdf", help="write a robot's generated URDF")
    p.add_argument("name", help="robot plugin name (e.g. dlr-hit-hand, aubo-i5, bionic-arm)")
    p.add_argument("--out", "-o", metavar="FILE", help="file to write (default: stdout)")
    p.set_defaults(func=_run)
