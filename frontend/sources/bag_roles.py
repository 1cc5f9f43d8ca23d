"""Which topic of a bag serves which role: by the options' names first, else by message type.

:func:`plan_roles` takes a bag's topics (name -> type, from its index) and the
:class:`BagOptions` and decides, role by role (:mod:`twinslam.frontend.sources.bag_topics`):

- a topic the options name and the bag holds is used when its type fits the role, and refused
  when it does not (an unused motion topic of another type is only a note);
- a topic the options name explicitly (not the default name) and the bag lacks is an error;
- otherwise the bag's topics of the role's type are the candidates: one candidate is used (a
  note says so), several are *ambiguous*: the plan names each with the exact flag that chooses
  it, and a role that the run needs (the scans, the motion source) is then an error.

Ground truth is taken by type only from topics whose name marks a motion-capture or
ground-truth source (:data:`TRUTH_WORDS`); other pose topics are listed as candidates.  Motion:
``BagOptions.motion`` names one source, or ``auto`` takes the first that the bag has in the
order of :data:`MOTION_PRIORITY` (measured wheels, odometry, ``/tf`` odom -> base, scan
matching, and last the commanded twist).  :attr:`Plan.motion_order` keeps the later ones, so
that the reader can fall back when a source turns out unusable (no robot description for wheel
speeds, no odom -> base transforms on ``/tf``), saying so.
"""

from __future__ import annotations

import shlex
from collections.abc import Mapping
from dataclasses import dataclass, field

from twinslam.frontend.sources.bag_topics import (
    EXPECTED_TYPES,
    MOTION_PRIORITY,
    ODOMETRY,
    OTHER_TOPICS,
    POSE_COV_STAMPED,
    POSE_STAMPED,
    TRANSFORM_STAMPED,
    TRUTH_WORDS,
    BagOptions,
)

#: The flag of each role's topic.
FLAGS: Mapping[str, str] = {
    "scan": "--scan-topic",
    "wheels": "--joint-topic",
    "odometry": "--odom-topic",
    "landmarks": "--landmark-topic",
    "truth": "--truth-topic",
    "twist": "--twist-topic",
    "wheel_pair": "--wheel-topics",
}
#: Roles that move the robot (scan matching aside).
MOTION_ROLE_NAMES = ("wheels", "wheel_pair", "odometry", "tf", "twist")
#: ``BagOptions.motion`` -> the roles that give that motion.
MOTION_ROLES: Mapping[str, tuple[str, ...]] = {
    "wheels": ("wheels", "wheel_pair"),
    "odom": ("odometry",),
    "tf": ("tf",),
    "scan": ("scan",),
    "twist": ("twist",),
}
_POSES = (POSE_STAMPED, POSE_COV_STAMPED, ODOMETRY, TRANSFORM_STAMPED)


@dataclass(frozen=True, slots=True)
class Plan:
    """Which topic each role uses, and what did not fit.

    ``roles``: role -> topic used (``wheel_pair``: ``"LEFT,RIGHT"``); ``motion_order``: the
    motion roles to try, best first (the first is the plan's motion); ``ambiguous``: role ->
    candidate topics; ``discovered``: roles whose topic was found by type (the command line
    that reproduces the plan needs their flags); ``candidates``: pose topics that may be
    ground truth.
    """

    roles: dict[str, str]
    wrong_types: dict[str, tuple[str, str]]
    missing_explicit: dict[str, str]
    notes: list[str]
    motion_order: tuple[str, ...] = ()
    motion_topics: dict[str, str] = field(default_factory=dict)
    ambiguous: dict[str, tuple[str, ...]] = field(default_factory=dict)
    discovered: frozenset[str] = frozenset()
    truth_candidates: tuple[str, ...] = ()

    @property
    def motion(self) -> str | None:
        return self.motion_order[0] if self.motion_order else None

    @property
    def wheel_pair(self) -> tuple[str, str] | None:
        pair = self.motion_topics.get("wheel_pair")
        if pair is None:
            return None
        left, right = pair.split(",")
        return left, right

    def choose_text(self, role: str) -> str:
        """``--flag A or --flag B``: how to choose among an ambiguous role's candidates."""
        flag = FLAGS.get(role, role)
        return " or ".join(f"{flag} {shlex.quote(t)}" for t in self.ambiguous[role])


def _topics_of(
    topics: Mapping[str, str | None], types: tuple[str, ...], skip: set[str]
) -> list[str]:
    return sorted(t for t, ty in topics.items() if ty in types and t not in skip)


def _truth_like(name: str) -> bool:
    low = name.lower()
    return any(word in low for word in TRUTH_WORDS)


def _wheel_pair_candidates(topics: Mapping[str, str | None]) -> list[tuple[str, str]]:
    """Pairs of scalar topics that look like two wheels' speeds: the only two scalar topics, or
    the only two whose names mention a wheel."""
    scalars = _topics_of(topics, EXPECTED_TYPES["wheel_pair"], set())
    if len(scalars) == 2:
        return [(scalars[0], scalars[1])]
    wheelish = [t for t in scalars if "wheel" in t.lower()]
    if len(wheelish) == 2:
        return [(wheelish[0], wheelish[1])]
    return [(a, b) for i, a in enumerate(wheelish) for b in wheelish[i + 1 :]]


def plan_roles(topics: Mapping[str, str | None], options: BagOptions) -> Plan:
    """The roles of a bag with topics ``topics`` (name -> type, ``None`` for several)."""
    asked = {**options.topics(), "twist": options.twist_topic, "tf": options.tf_topic}
    defaults = {**BagOptions().topics(), **OTHER_TOPICS}
    roles: dict[str, str] = {}
    wrong: dict[str, tuple[str, str]] = {}
    missing: dict[str, str] = {}
    notes: list[str] = []
    ambiguous: dict[str, tuple[str, ...]] = {}
    discovered: set[str] = set()
    for role, topic in asked.items():
        if topic is None:
            continue
        if topic in topics:
            msgtype = topics[topic] or "(several types)"
            if msgtype not in EXPECTED_TYPES[role]:
                wrong[role] = (topic, msgtype)
            elif (
                role == "truth" and msgtype == EXPECTED_TYPES["tf"][0] and not options.truth_frames
            ):
                wrong[role] = (topic, f"{msgtype} without --truth-frames PARENT,CHILD")
            else:
                roles[role] = topic
            continue
        if topic != defaults[role]:
            missing[role] = topic
            continue
        if role in ("tf", "tf_static"):
            continue
        taken = set(roles.values())
        if role == "truth":
            found = [t for t in _topics_of(topics, _POSES, taken) if _truth_like(t) and t != topic]
        elif role == "odometry":
            found = [t for t in _topics_of(topics, (ODOMETRY,), taken) if not _truth_like(t)]
        elif role == "landmarks":
            found = []  # a MarkerArray may show anything: only the named topic is landmarks
        else:
            found = _topics_of(topics, EXPECTED_TYPES[role], taken)
        if len(found) == 1:
            roles[role] = found[0]
            discovered.add(role)
            notes.append(
                f"{role}: {found[0]} ({topics[found[0]]}, the bag's only candidate; "
                f"{FLAGS[role]} chooses another)"
            )
        elif len(found) > 1:
            ambiguous[role] = tuple(found)
    if options.wheel_topics is not None:
        for t in options.wheel_topics:
            if t not in topics:
                missing["wheel_pair"] = t
            elif topics[t] not in EXPECTED_TYPES["wheel_pair"]:
                wrong["wheel_pair"] = (t, topics[t] or "(several types)")
        if "wheel_pair" not in missing and "wheel_pair" not in wrong:
            roles["wheel_pair"] = ",".join(options.wheel_topics)
    else:
        pairs = _wheel_pair_candidates(topics)
        if len(pairs) == 1:
            roles["wheel_pair"] = ",".join(pairs[0])
            discovered.add("wheel_pair")
        elif len(pairs) > 1:
            ambiguous["wheel_pair"] = tuple(",".join(p) for p in pairs)
    truth_candidates = tuple(
        t
        for t in _topics_of(topics, _POSES, set(roles.values()))
        if "truth" not in roles and t not in ambiguous.get("truth", ())
    )

    # motion ----------------------------------------------------------------------------------
    order: list[str] = []
    choices = MOTION_PRIORITY if options.motion == "auto" else (options.motion,)
    for motion in choices:
        order.extend(r for r in MOTION_ROLES[motion] if r in roles)
    chosen = order[0] if order else None
    for role in list(wrong):
        if role in MOTION_ROLE_NAMES and chosen is not None and role != chosen:
            topic, msgtype = wrong.pop(role)
            notes.append(f"{topic} ({msgtype}) is not used: motion comes from {roles[chosen]}")
    if "wheels" in roles and "odometry" in roles and chosen == "wheels":
        notes.append(
            f"motion from {roles['wheels']} (wheel angles); {roles['odometry']} is not used"
        )
    if "scan" not in roles and "scan" not in wrong and "scan" not in ambiguous:
        notes.append(
            f"no scan topic: the bag has no {options.scan_topic} (sensor_msgs/LaserScan), "
            "so there is no lidar data and the recording has no scans"
        )
    if chosen is None:
        wanted = "any motion source" if options.motion == "auto" else f"motion {options.motion}"
        notes.append(
            f"no motion source: the bag has not {wanted} (sensor_msgs/JointState, std_msgs "
            "Float64/Float32 wheel speeds, nav_msgs/Odometry, /tf odom -> base, "
            "geometry_msgs/Twist or LaserScans for scan matching)"
        )
    elif chosen == "odometry":
        notes.append(f"odometry only: motion from the twists on {roles['odometry']}")
    elif chosen == "twist":
        notes.append(
            f"motion from the commanded velocity on {roles['twist']}: commanded, not measured"
        )
    elif chosen == "scan":
        notes.append(f"motion from scan matching of {roles['scan']}")
    motion_topics = {r: roles[r] for r in order}
    for role in MOTION_ROLE_NAMES:
        roles.pop(role, None)
    if chosen is not None and chosen != "scan":
        roles[chosen] = motion_topics[chosen]
    return Plan(
        roles=roles,
        wrong_types=wrong,
        missing_explicit=missing,
        notes=notes,
        motion_order=tuple(order),
        motion_topics=motion_topics,
        ambiguous=ambiguous,
        discovered=frozenset(discovered),
        truth_candidates=truth_candidates,
    )


__all__ = ["FLAGS", "MOTION_ROLES", "Plan", "plan_roles"]
