"""Key expressions, all under a configurable prefix (default ``raptor``) and a robot name.

==================================  ===========  =================================================
key                                 kind         contents
==================================  ===========  =================================================
``<prefix>/<robot>/pose``           publication  pose estimate (10 Hz by default)
``<prefix>/<robot>/state``          publication  mission state (on change and at 1 Hz)
``<prefix>/<robot>/health``         publication  devices, estimator, holds (1 Hz)
``<prefix>/<robot>/telemetry``      publication  battery, currents, counters, loop timing (1 Hz)
``<prefix>/<robot>/obstacle``       publication  an obstacle the robot was blocked by (each once)
``<prefix>/<robot>/cmd/<verb>``     queryable    operator commands, each answered ok or error
``<prefix>/<robot>/alive``          liveliness   present while the robot's link runs
``<prefix>/<robot>/operator/<id>``  liveliness   held by a watching operator (link-loss policy)
``<prefix>/planner/plan``           queryable    the laptop's planner service
``<prefix>/planner/replan``         queryable    its replan of the rest around keep-outs
``<prefix>/planner/alive``          liveliness   present while a planner service runs
==================================  ===========  =================================================

Names are single key chunks of letters, digits, ``_``, ``-`` and ``.``, so that no name can smuggle
a wildcard (``*``, ``**``) or a separator into another robot's keys. ``planner`` is reserved.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from raptor.runtime.api import VERBS

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,62}$")
RESERVED = frozenset({"planner"})
TOPICS = ("pose", "state", "health", "telemetry")


def check_name(name: str, what: str = "robot name") -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(f"{what}: {name!r} must be 1-63 letters, digits, '_', '-' or '.', "
                         "starting with a letter or digit")
    return name


def check_prefix(prefix: str) -> str:
    if not isinstance(prefix, str) or not prefix:
        raise ValueError("prefix: must be a non-empty key like 'raptor' or 'site/raptor'")
    for chunk in prefix.split("/"):
        check_name(chunk, "prefix")
    return prefix


@dataclass(frozen=True)
class RobotKeys:
    """The keys of one robot."""

    robot: str
    prefix: str = "raptor"

    def __post_init__(self) -> None:
        check_prefix(self.prefix)
        check_name(self.robot)
        if self.robot in RESERVED:
            raise ValueError(f"robot name: {self.robot!r} is reserved")

    @property
    def base(self) -> str:
        return f"{self.prefix}/{self.robot}"

    def topic(self, name: str) -> str:
        if name not in TOPICS:
            raise ValueError(f"topic: {name!r} is not one of {', '.join(TOPICS)}")
        return f"{self.base}/{name}"

    @property
    def pose(self) -> str:
        return self.topic("pose")

    @property
    def state(self) -> str:
        return self.topic("state")

    @property
    def health(self) -> str:
        return self.topic("health")

    @property
    def telemetry(self) -> str:
        return self.topic("telemetry")

    @property
    def obstacle(self) -> str:
        """Not one of :data:`TOPICS` (the console subscribes to those): published once per
        blocked detection, the full list repeated in ``health``."""
        return f"{self.base}/obstacle"

    def cmd(self, verb: str) -> str:
        if verb not in VERBS:
            raise ValueError(f"command: {verb!r} is not one of {', '.join(VERBS)}")
        return f"{self.base}/cmd/{verb}"

    @property
    def cmd_all(self) -> str:
        """The robot's single queryable covers every verb (the verb is the last chunk)."""
        return f"{self.base}/cmd/*"

    @property
    def alive(self) -> str:
        return f"{self.base}/alive"

    def operator(self, ident: str) -> str:
        return f"{self.base}/operator/{check_name(ident, 'operator id')}"

    @property
    def operators(self) -> str:
        return f"{self.base}/operator/*"

    def verb_of(self, key: str) -> str | None:
        """The verb a query on ``key`` names for this robot, or None: the last chunk of a
        ``<prefix>/<robot>/cmd/<verb>`` key, also when the rest is a wildcard that covers this
        robot (``raptor/*/cmd/status``); None when the verb itself is a wildcard or the key
        does not reach this robot's ``cmd/`` keys."""
        import zenoh

        verb = key.rsplit("/", 1)[-1]
        if not verb or "*" in verb or "$" in verb:
            return None
        try:
            mine = zenoh.KeyExpr(f"{self.base}/cmd/{verb}")
            return verb if zenoh.KeyExpr(key).intersects(mine) else None
        except zenoh.ZError:
            return None


def planner_plan(prefix: str = "raptor") -> str:
    return f"{check_prefix(prefix)}/planner/plan"


def planner_replan(prefix: str = "raptor") -> str:
    return f"{check_prefix(prefix)}/planner/replan"


def planner_alive(prefix: str = "raptor") -> str:
    return f"{check_prefix(prefix)}/planner/alive"


def all_alive(prefix: str = "raptor") -> str:
    """Matches every robot's (and the planner's) liveliness token under ``prefix``."""
    return f"{check_prefix(prefix)}/*/alive"
