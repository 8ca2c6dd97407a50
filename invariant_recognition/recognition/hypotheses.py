"""From model-base hits to object hypotheses (Forsyth et al. §III-A "Model Matching").

Every pair of image conics whose invariants index a model pair is a
:class:`Match`: a correspondence of two image conics with two model conics.
An object instance with ``k`` conics in view gives up to ``k (k - 1) / 2``
matches of the same model; :func:`group_matches` joins them into one
:class:`Hypothesis` when they are *consistent*: same model, sharing at least
one image conic, and never mapping one model conic to two image conics (or
one image conic to two model conics).  Conflicting matches of the same model
stay separate hypotheses; verification decides between them.

Indices: image conic indices are positions in the frame's list of fitted
conics; model conic indices are positions in the model's list of conics.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

__all__ = ["Match", "Hypothesis", "match_from_hit", "group_matches"]


@dataclass(frozen=True)
class Match:
    """Image conics ``image_pair`` correspond to model conics ``model_pair`` (same order).

    ``distance``: the lookup distance in units of the model's tolerance;
    ``invariants``: the image pair's ``(I1, I2)`` in ``image_pair`` order.
    """

    model_id: int
    label: str
    image_pair: tuple[int, int]
    model_pair: tuple[int, int]
    distance: float
    invariants: tuple[float, float]

    @property
    def correspondences(self) -> dict[int, int]:
        """Model conic index -> image conic index."""
        return {self.model_pair[0]: self.image_pair[0], self.model_pair[1]: self.image_pair[1]}


@dataclass(frozen=True)
class Hypothesis:
    """One candidate object instance: a model and consistent conic correspondences.

    ``correspondences``: model conic index -> image conic index.
    ``matches``: the matches it was built from, best (smallest distance) first.
    """

    model_id: int
    label: str
    correspondences: Mapping[int, int]
    matches: tuple[Match, ...]

    @property
    def distance(self) -> float:
        """Best lookup distance of its matches (tolerance units)."""
        return self.matches[0].distance

    @property
    def image_conics(self) -> tuple[int, ...]:
        """Image conic indices it explains, in model conic order."""
        return tuple(self.correspondences[m] for m in sorted(self.correspondences))


def match_from_hit(
    image_pair: tuple[int, int],
    invariants: tuple[float, float],
    model_id: int,
    label: str,
    model_pair: tuple[int, int],
    swapped: bool | None,
    distance: float,
    other_distance: float | None = None,
) -> list[Match]:
    """The match(es) a model-base hit stands for.

    ``swapped`` False: the image pair's first conic is the model pair's
    first; True: the reverse; None (an order-free lookup): both assignments.
    ``other_distance``: the lookup distance of the other assignment, when
    it is also within reach (a model pair whose two invariants are close,
    so the order is ambiguous): both matches are returned, each with its
    distance.
    """
    i, j = image_pair
    a, b = model_pair
    if swapped is None:
        return [Match(model_id, label, (i, j), order, float(distance), invariants) for order in ((a, b), (b, a))]
    best, other = ((b, a), (a, b)) if swapped else ((a, b), (b, a))
    out = [Match(model_id, label, (i, j), best, float(distance), invariants)]
    if other_distance is not None:
        out.append(Match(model_id, label, (i, j), other, float(other_distance), invariants))
    return out


def group_matches(matches: Iterable[Match]) -> list[Hypothesis]:
    """Consistent groups of ``matches`` (module docstring), best distance first.

    Greedy in order of distance: a match joins the first group of its model
    that it shares a correspondence with and does not contradict; groups
    that become joinable are merged until none is.
    """
    groups: list[_Group] = []
    for match in sorted(matches, key=lambda m: m.distance):
        for group in groups:
            if group.model_id == match.model_id and group.accepts(match.correspondences):
                group.add(match)
                break
        else:
            groups.append(_Group(match))
    merged = True
    while merged:
        merged = False
        for x in range(len(groups)):
            for y in range(x + 1, len(groups)):
                if groups[x].model_id == groups[y].model_id and groups[x].accepts(groups[y].mapping):
                    for match in groups[y].matches:
                        groups[x].add(match)
                    del groups[y]
                    merged = True
                    break
            if merged:
                break
    hypotheses = [g.freeze() for g in groups]
    hypotheses.sort(key=lambda h: (-len(h.correspondences), h.distance))
    return hypotheses


class _Group:
    """A growing set of consistent matches of one model."""

    def __init__(self, first: Match) -> None:
        self.model_id = first.model_id
        self.label = first.label
        self.mapping: dict[int, int] = {}
        self.matches: list[Match] = []
        self.add(first)

    def accepts(self, mapping: Mapping[int, int]) -> bool:
        """True when ``mapping`` shares a correspondence with this group and contradicts none."""
        shared = False
        inverse = {img: mod for mod, img in self.mapping.items()}
        for mod, img in mapping.items():
            if mod in self.mapping and self.mapping[mod] != img:
                return False
            if img in inverse and inverse[img] != mod:
                return False
            shared = shared or self.mapping.get(mod) == img
        return shared

    def add(self, match: Match) -> None:
        self.mapping.update(match.correspondences)
        if match not in self.matches:
            self.matches.append(match)

    def freeze(self) -> Hypothesis:
        ordered = tuple(sorted(self.matches, key=lambda m: m.distance))
        return Hypothesis(self.model_id, self.label, dict(self.mapping), ordered)
