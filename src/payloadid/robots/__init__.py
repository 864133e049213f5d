"""Robot catalog: typed specs from published figures, and loaders for user descriptions."""

from payloadid.robots.catalog import get_robot, register_robot, robot_names
from payloadid.robots.loader import resolve_robot, spec_from_file
from payloadid.robots.spec import Joint, Link, RobotSpec

__all__ = ["Joint", "Link", "RobotSpec", "get_robot", "register_robot", "resolve_robot", "robot_names", "spec_from_file"]
