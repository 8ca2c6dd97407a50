"""QoS profiles as rosbag2 records them (``offered_qos_profiles``) and back to rclpy.

A bag stores, for every topic, the QoS profiles the publishers of that topic
*offered* when it was recorded: a YAML sequence, one mapping per publisher.
rosbag2 Jazzy (metadata version 9) writes policies as strings::

    - history: keep_last
      depth: 10
      reliability: reliable
      durability: volatile
      deadline:
        sec: 9223372036
        nsec: 854775807
      lifespan: ...
      liveliness: automatic
      liveliness_lease_duration: ...
      avoid_ros_namespace_conventions: false

Older bags (version <= 8) use the rmw enum integers; both are read.  Durations
are ``sec``/``nsec``; ``9223372036 s 854775807 ns`` (2^63-1 ns) is "infinite",
and the Foxy-era infinities of Fast DDS, Connext and Cyclone DDS are read as
infinite too.  :class:`OfferedQos` is a plain record; rclpy is imported only
by the functions that convert to and from :class:`rclpy.qos.QoSProfile`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Sequence

from invariant_recognition.errors import BagError
from invariant_recognition.yaml_text import load_yaml

from . import _yaml

__all__ = [
    "INFINITE_NS",
    "OfferedQos",
    "DEFAULT_OFFERED_QOS",
    "qos_profiles_to_yaml",
    "qos_profiles_from_yaml",
    "offered_qos_from_rclpy",
    "playback_qos",
    "recording_qos",
]

#: RMW_DURATION_INFINITE in nanoseconds (2^63 - 1).
INFINITE_NS = 2**63 - 1
_NS = 1_000_000_000
# (sec, nsec) pairs older rmw implementations reported for "infinite".
_FOXY_INFINITIES = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF)}
_CYCLONE_FOXY_INFINITE_NS = 0x7FFFFFFFFFFFFFFF

# rmw enum values, in enum order (the integers of metadata version <= 8).
_HISTORY = ("system_default", "keep_last", "keep_all", "unknown")
_RELIABILITY = ("system_default", "reliable", "best_effort", "unknown", "best_available")
_DURABILITY = ("system_default", "transient_local", "volatile", "unknown", "best_available")
_LIVELINESS = ("system_default", "automatic", "manual_by_node", "manual_by_topic", "unknown", "best_available")


@dataclass(frozen=True)
class OfferedQos:
    """One QoS profile offered by a publisher, as a bag records it.

    Policies are the lower-case rmw names (``keep_last``, ``reliable``,
    ``transient_local``, ``automatic``...); ``depth`` in messages; durations in
    nanoseconds (:data:`INFINITE_NS` = infinite, 0 = unspecified).
    """

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = "automatic"
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def to_dict(self) -> dict[str, Any]:
        """The mapping rosbag2 Jazzy writes for this profile (field order as rosbag2)."""
        return {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": _duration_to_dict(self.deadline_ns),
            "lifespan": _duration_to_dict(self.lifespan_ns),
            "liveliness": self.liveliness,
            "liveliness_lease_duration": _duration_to_dict(self.liveliness_lease_duration_ns),
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }


#: What :class:`~msg_adapters.bag.BagWriter` records for a topic added without QoS:
#: the offer of an rclpy publisher created with ``QoSProfile(depth=10)``.
DEFAULT_OFFERED_QOS = OfferedQos()


def _duration_to_dict(ns: int) -> dict[str, int]:
    return {"sec": ns // _NS, "nsec": ns % _NS}


def _duration_from(node: Any, where: str) -> int:
    try:
        sec, nsec = int(node["sec"]), int(node["nsec"])
    except (TypeError, KeyError, ValueError):
        raise BagError(f"offered_qos_profiles: {where} is not a sec/nsec mapping: {node!r}") from None
    if (sec, nsec) in _FOXY_INFINITIES:
        return INFINITE_NS
    ns = sec * _NS + nsec
    return INFINITE_NS if ns >= _CYCLONE_FOXY_INFINITE_NS else ns


def _policy_from(node: Any, names: Sequence[str], where: str) -> str:
    if isinstance(node, bool):
        raise BagError(f"offered_qos_profiles: {where} has no policy value: {node!r}")
    if isinstance(node, int):
        if 0 <= node < len(names):
            return names[node]
        raise BagError(f"offered_qos_profiles: {where} enum value {node} out of range")
    text = str(node).lower()
    if text not in names:
        raise BagError(f"offered_qos_profiles: unknown {where} policy {node!r}")
    return text


def qos_profiles_to_yaml(profiles: Iterable[OfferedQos]) -> str:
    """The ``offered_qos_profiles`` channel metadata string (rosbag2 Jazzy layout)."""
    return _yaml.dump([p.to_dict() for p in profiles])


def _profile_from_dict(node: Any) -> OfferedQos:
    if not isinstance(node, dict):
        raise BagError(f"offered_qos_profiles: expected a mapping per profile, got {node!r}")
    try:
        return OfferedQos(
            history=_policy_from(node["history"], _HISTORY, "history"),
            depth=int(node["depth"]),
            reliability=_policy_from(node["reliability"], _RELIABILITY, "reliability"),
            durability=_policy_from(node["durability"], _DURABILITY, "durability"),
            deadline_ns=_duration_from(node["deadline"], "deadline"),
            lifespan_ns=_duration_from(node["lifespan"], "lifespan"),
            liveliness=_policy_from(node["liveliness"], _LIVELINESS, "liveliness"),
            liveliness_lease_duration_ns=_duration_from(node["liveliness_lease_duration"], "liveliness_lease_duration"),
            avoid_ros_namespace_conventions=bool(node.get("avoid_ros_namespace_conventions", False)),
        )
    except KeyError as exc:
        raise BagError(f"offered_qos_profiles: profile lacks {exc.args[0]!r}: {node!r}") from None


def qos_profiles_from_yaml(text: str | list | None) -> list[OfferedQos]:
    """Parse ``offered_qos_profiles`` (a YAML string, or the already parsed list).

    Empty text gives an empty list; malformed text raises :class:`BagError`.
    """
    if text is None or text == "":
        return []
    if isinstance(text, str):
        node = load_yaml(text, lambda reason: BagError(f"offered_qos_profiles is not YAML: {reason}"))
    else:
        node = text
    if node is None:
        return []
    if not isinstance(node, list):
        raise BagError(f"offered_qos_profiles is not a sequence: {text!r}")
    return [_profile_from_dict(item) for item in node]


def _duration_ns(duration: Any) -> int:
    ns = int(duration.nanoseconds)
    # Unspecified (0) means the DDS default, which is infinite; the graph reports it so.
    return INFINITE_NS if ns <= 0 or ns >= INFINITE_NS else ns


def offered_qos_from_rclpy(profile: Any) -> OfferedQos:
    """An :class:`OfferedQos` from an :class:`rclpy.qos.QoSProfile`.

    Unspecified durations (0) are recorded as infinite, the value DDS uses for
    them and the one a publisher's offer shows in the ROS graph.
    """
    return OfferedQos(
        history=profile.history.name.lower(),
        depth=int(profile.depth),
        reliability=profile.reliability.name.lower(),
        durability=profile.durability.name.lower(),
        deadline_ns=_duration_ns(profile.deadline),
        lifespan_ns=_duration_ns(profile.lifespan),
        liveliness=profile.liveliness.name.lower(),
        liveliness_lease_duration_ns=_duration_ns(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def _rclpy_duration(ns: int) -> Any:
    from rclpy.duration import Duration

    # Infinite and unspecified both mean "no limit" to a publisher.
    return Duration(nanoseconds=0 if ns >= INFINITE_NS else ns)


def _usable(value: str, fallback: str) -> str:
    return fallback if value in ("unknown", "system_default", "best_available") else value


def playback_qos(offers: Sequence[OfferedQos], depth: int = 10) -> Any:
    """The :class:`rclpy.qos.QoSProfile` a player publishes a recorded topic with.

    As rosbag2's player: the recorded offer if all publishers offered the same
    compatibility-relevant policies (reliability, durability, deadline,
    liveliness), otherwise (or with no record) system defaults; history is
    always ``keep_last`` with ``depth``.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth)
    if not offers:
        return profile
    first = offers[0]
    key = (first.reliability, first.durability, first.deadline_ns, first.liveliness, first.liveliness_lease_duration_ns)
    if any((o.reliability, o.durability, o.deadline_ns, o.liveliness, o.liveliness_lease_duration_ns) != key for o in offers[1:]):
        return profile
    profile.reliability = ReliabilityPolicy[_usable(first.reliability, "reliable").upper()]
    profile.durability = DurabilityPolicy[_usable(first.durability, "volatile").upper()]
    profile.liveliness = LivelinessPolicy[_usable(first.liveliness, "automatic").upper()]
    profile.deadline = _rclpy_duration(first.deadline_ns)
    profile.lifespan = _rclpy_duration(first.lifespan_ns)
    profile.liveliness_lease_duration = _rclpy_duration(first.liveliness_lease_duration_ns)
    return profile


def recording_qos(offers: Sequence[OfferedQos], depth: int = 100) -> Any:
    """The :class:`rclpy.qos.QoSProfile` a recorder subscribes with, given the publishers' offers.

    As rosbag2's recorder: reliable only if every publisher offers reliable,
    transient-local only if every publisher offers it (so that subscription
    matches all of them); ``keep_last`` with ``depth``.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = bool(offers) and all(o.reliability == "reliable" for o in offers)
    latched = bool(offers) and all(o.durability == "transient_local" for o in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )
