"""Edgel chains: linking, drop-out repair, corners, rejection (Forsyth et al. §III-A).

"The edgels found are then chained into a system of curves; sharp corners
are broken, straight lines and image curves that are too short for conic
fitting are rejected.  Single pixel drop-outs in edges are repaired."

Linking: single-pixel drop-outs between two curve ends are filled, the map
is thinned to one pixel in the 8-connected sense (Canny leaves two-pixel
staircases on diagonals), then OpenCV's border follower
(``cv2.findContours``, 8-connected, no approximation) traces it.  A thin
curve's border visits each of its pixels twice (out and back), so each pixel
is kept at its first visit only; the kept runs are re-joined where their end
pixels touch one another and nothing else.  All per-pixel work is
vectorised in numpy; the only Python loops run over runs (curves), not
pixels; thinning looks each pixel's packed 8-neighbourhood up in a
256-entry table.  Drop-out repair, thinning, the first visits and the joins run in a
compiled kernel (``_kernels/curve_links.cpp``) when it is built, with this
module's numpy/Python code as its reference.  Corner breaking and the straightness test have one-chain
and many-chain (vectorised, pieces of all chains in one pass) forms.

Chains are ordered lists of edgel indices into :class:`~.edges.Edgels`, so
they carry the sub-pixel positions.  Pixels added by drop-out repair have no
edgel of their own and are left out of the chains (they only link), and so
are edgels whose position is not reliable (``Edgels.reliable``: a clipped
edge whose step could not be placed).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

from ._scratch import scratch
from .edges import Edgels
from .._kernel_switch import KernelSwitch
from ..errors import InputError

_switch = KernelSwitch("_curve_kernel", __name__, "linking on the numpy path")
kernel_available = _switch.available
use_compiled_kernel = _switch.use

__all__ = [
    "CurveParams",
    "CurveChains",
    "repair_dropouts",
    "thin_edges",
    "link_edgels",
    "turning_angles",
    "split_at_corners",
    "split_many_at_corners",
    "CornerPieces",
    "corner_pieces",
    "line_rms",
    "line_rms_many",
    "is_straight",
    "kernel_available",
    "use_compiled_kernel",
]



@dataclass(frozen=True)
class CurveParams:
    """Parameters of curve extraction.

    ``min_length``: fewest edgels a curve needs to be fitted (conics have
    5 degrees of freedom; shorter curves give unstable fits).
    ``corner_angle_deg``: turning angle (degrees) between the chords
    ``span`` pixels back and ``span`` pixels ahead above which a chain point
    is a corner.  ``corner_span``: that chord length, in chain pixels.
    ``straight_rms``: a curve whose RMS distance from its best line is below
    this many px is straight (and rejected).  ``repair_gaps``: bridge
    single-pixel drop-outs between two curve ends.
    """

    min_length: int = 20
    corner_angle_deg: float = 60.0
    corner_span: int = 4
    straight_rms: float = 0.25
    repair_gaps: bool = True

    def __post_init__(self) -> None:
        if self.min_length < 5:
            raise InputError(f"min_length must be >= 5 edgels (a conic has 5 dof), got {self.min_length}")
        if not (0 < self.corner_angle_deg < 180):
            raise InputError(f"corner_angle_deg must be in (0, 180), got {self.corner_angle_deg}")
        if self.corner_span < 1:
            raise InputError(f"corner_span must be >= 1 px, got {self.corner_span}")
        if not (self.straight_rms >= 0 and math.isfinite(self.straight_rms)):
            raise InputError(f"straight_rms must be >= 0 px, got {self.straight_rms}")


@dataclass(frozen=True)
class CurveChains:
    """Ordered edgel chains, concatenated.

    ``edgel_index``: (m,) int32 edgel indices, chain after chain, each in
    order along its curve.  ``offsets``: (k + 1,) int64, chain ``i`` is
    ``edgel_index[offsets[i]:offsets[i + 1]]``.  ``closed``: (k,) bool, the
    chain's last edgel is next to its first.
    """

    edgel_index: np.ndarray
    offsets: np.ndarray
    closed: np.ndarray

    def __len__(self) -> int:
        return len(self.closed)

    def chain(self, i: int) -> np.ndarray:
        """Edgel indices of chain ``i``, in order."""
        return self.edgel_index[self.offsets[i] : self.offsets[i + 1]]

    def lengths(self) -> np.ndarray:
        """(k,) number of edgels of each chain."""
        return np.diff(self.offsets)


# 8-neighbourhood offsets (dy, dx), counter-clockwise from east (Yokoi's x1..x8).
_RING = [(0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1), (1, 0), (1, 1)]


def repair_dropouts(edge_map: np.ndarray) -> np.ndarray:
    """Edge map with single-pixel gaps between curve ends filled.

    ``edge_map``: (h, w), non-zero at edge pixels.  Curve ends are edge
    pixels with exactly one 8-neighbour; for two ends two pixels apart, the
    background pixel between them is filled.  Returns a new 0/1 uint8 map.
    """
    pad = np.pad((np.asarray(edge_map) > 0).astype(np.uint8), 1)
    _repair_padded(pad, np.flatnonzero(pad))
    return pad[1:-1, 1:-1].copy()


def thin_edges(edge_map: np.ndarray, iterations: int = 2) -> np.ndarray:
    """Edge map thinned to one pixel in the 8-connected sense.

    Canny leaves 4-connected staircases (two pixels wide along diagonals);
    the border follower would then skip pixels on its way out and leave them
    as fragments.  Each pass removes the *simple* pixels (Yokoi's
    8-connectivity number is 1, so removal joins nothing and splits nothing)
    that are not curve ends, in two checkerboard half-passes so that no two
    4-neighbours go at once.  Returns a new 0/1 uint8 map.
    """
    pad = np.pad((np.asarray(edge_map) > 0).astype(np.uint8), 1)
    _thin_padded(pad, np.flatnonzero(pad), iterations)
    return pad[1:-1, 1:-1].copy()


def link_edgels(edgels: Edgels, params: CurveParams = CurveParams()) -> CurveChains:
    """Chain the edge pixels of ``edgels`` into ordered curves.

    Drop-outs are repaired first (when ``params.repair_gaps``), then the map
    is thinned (:func:`thin_edges`).  Chains are not split at corners and not
    filtered here; see :func:`split_at_corners` and :func:`is_straight`.
    """
    h, w = edgels.index_map.shape
    pad = scratch("curves.pad", (h + 2, w + 2), np.uint8)
    pad.fill(0)
    lin = (edgels.pixels[:, 1].astype(np.intp) + 1) * (w + 2) + edgels.pixels[:, 0].astype(np.intp) + 1
    pad.ravel()[lin] = 1
    if params.repair_gaps:
        lin = _repair_padded(pad, lin)
    _thin_padded(pad, lin, iterations=2)
    pix, lengths, closed_runs = _linked_runs(pad)
    if len(lengths) == 0:
        return _pack([], [])
    # Border-follower points are in padded coordinates; map them to edgels at once.
    idx = edgels.indices_at(pix[:, 0] - 1, pix[:, 1] - 1)  # (a gather: ten times faster than [y, x])
    run_of = np.repeat(np.arange(len(lengths)), lengths)
    good = idx >= 0
    if edgels.reliable is not None:  # unreliable edgels link their neighbours but are left out of the chains
        good[good] = edgels.reliable[idx[good]]
    idx, run_of = idx[good], run_of[good]
    counts = np.bincount(run_of, minlength=len(lengths))
    keep = counts > 0
    offsets = np.concatenate([[0], np.cumsum(counts[keep])]).astype(np.int64)
    closed = closed_runs[keep]
    return CurveChains(edgel_index=idx.astype(np.int32), offsets=offsets, closed=closed)


class _LinkedRuns(NamedTuple):
    """Traced curves of an edge map: ``pixels`` (m, 2) int (x, y), curve after curve; ``lengths`` (r,) pixels
    per curve; ``closed`` (r,) bool."""

    pixels: np.ndarray
    lengths: np.ndarray
    closed: np.ndarray


def _linked_runs(edge_map: np.ndarray) -> _LinkedRuns:
    """The border follower's first-visit runs of the 0/1 ``edge_map``, joined where their ends touch.

    Runs in the compiled kernel when it is in use, else on the reference
    (:func:`_first_visit_runs` then :func:`_join_touching_runs`).
    """
    kernel = _switch.active
    if kernel is None:
        runs = _join_touching_runs(_first_visit_runs(edge_map))
        if not runs:
            return _LinkedRuns(np.zeros((0, 2), dtype=np.int32), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool))
        return _LinkedRuns(np.concatenate([r for r, _ in runs]), np.array([len(r) for r, _ in runs], dtype=np.int64),
                           np.array([c for _, c in runs], dtype=bool))
    contours, _ = cv2.findContours(edge_map, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return _LinkedRuns(np.zeros((0, 2), dtype=np.int32), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool))
    lengths = np.fromiter((len(c) for c in contours), dtype=np.int64, count=len(contours))
    pts = np.concatenate(contours).reshape(-1, 2)
    return _LinkedRuns(*kernel.link_runs(pts, lengths, edge_map.shape[1], edge_map.shape[0]))


@functools.lru_cache(maxsize=8)
def _ring_offsets(width: int) -> np.ndarray:
    """Flat-index offsets of the 8-neighbours (in :data:`_RING` order) in a map ``width`` wide (read-only, cached)."""
    out = np.array([dy * width + dx for dy, dx in _RING], dtype=np.intp)
    out.flags.writeable = False
    return out


def _repair_padded(pad: np.ndarray, lin: np.ndarray) -> np.ndarray:
    """Fill drop-outs in the padded 0/1 map in place; return the new flat pixel list.

    For each pair of curve ends two pixels apart (Chebyshev distance 2),
    the background pixel between them (their midpoint, rounded toward the
    first end) is set.  Runs in the compiled kernel when it is in use.
    """
    if len(lin) == 0:
        return lin
    width = pad.shape[1]
    kernel = _switch.active
    if kernel is not None:
        filled = kernel.repair(pad, np.asarray(lin, dtype=np.int64), _ring_offsets(width).astype(np.int64))
        return np.concatenate([lin, filled]) if len(filled) else lin
    flat = pad.ravel()
    ends = lin[flat[lin[None, :] + _ring_offsets(width)[:, None]].sum(axis=0, dtype=np.uint8) == 1].astype(np.int64)
    if len(ends) < 2:
        return lin
    sorted_keys = np.sort(ends)
    fills: list[np.ndarray] = []
    for dy in range(0, 3):
        for dx in range(-2, 3):
            # Chebyshev distance 2; each pair once (dy > 0, or dy == 0 and dx > 0).
            if max(abs(dy), abs(dx)) != 2 or (dy == 0 and dx < 0):
                continue
            probe = ends + dy * width + dx
            pos = np.minimum(np.searchsorted(sorted_keys, probe), len(sorted_keys) - 1)
            hit = sorted_keys[pos] == probe
            mid = ends[hit] + int(dy / 2) * width + int(dx / 2)
            fills.append(mid[flat[mid] == 0])
    fill = np.concatenate(fills)
    if len(fill) == 0:
        return lin
    flat[fill] = 1
    return np.concatenate([lin, fill])


def _thin_padded(pad: np.ndarray, lin: np.ndarray, iterations: int) -> None:
    """Remove simple non-end pixels from the padded 0/1 map in place (see thin_edges).

    Each pixel's 8-neighbourhood is packed into a byte (bit k: neighbour k
    of :data:`_RING`) and looked up in :data:`_REMOVABLE`.
    """
    width = pad.shape[1]
    kernel = _switch.active
    if kernel is not None:
        kernel.thin(pad, np.asarray(lin, dtype=np.int64), iterations, _ring_offsets(width).astype(np.int64), _REMOVABLE)
        return
    flat = pad.ravel()
    parity = (lin - (lin // width) * (width - 1)) & 1  # (row + column) & 1
    by_phase = [lin[parity == 0], lin[parity == 1]]
    offsets = _ring_offsets(width)
    for _ in range(iterations):
        changed = False
        for phase in (0, 1):
            cand = by_phase[phase]
            code = np.zeros(len(cand), dtype=np.uint8)
            for bit, off in enumerate(offsets):
                code |= flat.take(cand + off) << np.uint8(bit)
            remove = _REMOVABLE[code]
            if np.any(remove):
                flat[cand[remove]] = 0
                by_phase[phase] = cand[~remove]
                changed = True
        if not changed:
            break


def _removable_table() -> np.ndarray:
    """(256,) bool: a pixel with this packed 8-neighbourhood is simple and not a curve end.

    Simple: Yokoi's 8-connectivity number is 1 (removal joins nothing and
    splits nothing); not an end: at least two neighbours.
    """
    codes = np.arange(256)
    p = (codes[None, :] >> np.arange(8)[:, None]) & 1
    q = 1 - p
    q9 = np.vstack([q, q[:1]])
    yokoi = sum(q9[k] - q9[k] * q9[k + 1] * q9[k + 2] for k in (0, 2, 4, 6))
    return (yokoi == 1) & (p.sum(axis=0) >= 2)


_REMOVABLE = _removable_table()


def turning_angles(pixels: np.ndarray, closed: bool, span: int) -> np.ndarray:
    """Turning angle (rad, signed) at each point of an ordered chain.

    The angle between the chord from ``span`` points back to the point and
    the chord from the point to ``span`` points ahead; chains that are not
    closed are clamped at their ends (angle 0 at the end points).
    """
    pts = np.asarray(pixels, dtype=np.float64)
    n = len(pts)
    if n < 3:
        return np.zeros(n)
    i = np.arange(n)
    if closed:
        back, ahead = (i - span) % n, (i + span) % n
    else:
        back, ahead = np.clip(i - span, 0, n - 1), np.clip(i + span, 0, n - 1)
    v1 = pts - pts[back]
    v2 = pts[ahead] - pts
    cross = v1[:, 0] * v2[:, 1] - v1[:, 1] * v2[:, 0]
    dot = np.einsum("ij,ij->i", v1, v2)
    return np.arctan2(cross, dot)


def split_at_corners(points: np.ndarray, closed: bool, params: CurveParams = CurveParams()) -> list[np.ndarray]:
    """Index arrays of the pieces of an ordered chain broken at sharp corners.

    ``points``: (n, 2) positions along the chain, px.  A corner is the point
    of largest turning within each run of points turning by more than
    ``params.corner_angle_deg``; the corner point itself is dropped.  A
    closed chain with corners is opened at its corners (the piece across the
    start is joined up).  Returns a list of index arrays into ``points``.
    """
    n = len(points)
    angles = np.abs(turning_angles(points, closed, params.corner_span))
    sharp = angles > math.radians(params.corner_angle_deg)
    if not np.any(sharp):
        return [np.arange(n)]
    corners = _run_maxima(angles, sharp)
    if closed:
        # Rotate the chain to start just after the first corner.
        start = corners[0]
        order = (np.arange(n) + start) % n
        corners = (corners - start) % n
        cuts = np.concatenate([np.sort(corners), [n]])
        pieces = [order[a + 1 : b] for a, b in zip(cuts[:-1], cuts[1:])]
    else:
        cuts = np.concatenate([[-1], corners, [n]])
        pieces = [np.arange(a + 1, b) for a, b in zip(cuts[:-1], cuts[1:])]
    return [p for p in pieces if len(p)]


@dataclass(frozen=True)
class CornerPieces:
    """Pieces of many chains broken at their sharp corners (see :func:`corner_pieces`).

    ``broken`` (k,) bool: the chain has at least one corner.  Piece ``i``
    belongs to chain ``chain[i]`` and is ``index[bounds[i]:bounds[i + 1]]``,
    indices into that chain in order along it; pieces come chain by chain,
    in order along each chain.  A chain without corners has no pieces here
    (it is one piece, itself).
    """

    broken: np.ndarray
    chain: np.ndarray
    index: np.ndarray
    bounds: np.ndarray


def split_many_at_corners(
    points: np.ndarray, offsets: np.ndarray, closed: np.ndarray, params: CurveParams = CurveParams()
) -> list[list[np.ndarray]]:
    """:func:`split_at_corners` of many chains at once.

    ``points``: (n, 2) positions of all chains, chain ``i`` being
    ``points[offsets[i]:offsets[i+1]]``; ``closed``: (k,) bool.  Returns, per
    chain, its pieces as index arrays into that chain (see
    :func:`corner_pieces` for the same as flat arrays).
    """
    found = corner_pieces(points, offsets, closed, params)
    out: list[list[np.ndarray]] = [[] if b else [np.arange(n)] for b, n in zip(found.broken, np.diff(offsets))]
    bounds = found.bounds.tolist()
    for c, a, b in zip(found.chain.tolist(), bounds[:-1], bounds[1:]):
        out[c].append(found.index[a:b])
    return out


def corner_pieces(
    points: np.ndarray, offsets: np.ndarray, closed: np.ndarray, params: CurveParams = CurveParams()
) -> CornerPieces:
    """The pieces of many chains broken at corners, as flat arrays (layout as :func:`split_many_at_corners`).

    The turning angles and corners of all chains are found in one
    vectorised pass, as are the pieces; a run of sharp points that wraps
    round a closed chain's start counts as two runs.
    """
    pts = np.asarray(points, dtype=np.float64)
    off = np.asarray(offsets, dtype=np.int64)
    k = len(off) - 1
    lengths = np.diff(off)
    chain = np.repeat(np.arange(k), lengths)
    start = np.repeat(off[:-1], lengths)
    local = np.arange(len(pts)) - start
    n_of = np.repeat(lengths, lengths)
    span = params.corner_span
    is_closed = np.repeat(np.asarray(closed, dtype=bool), lengths)
    back, ahead = local - span, local + span
    if span < lengths.min(initial=span + 1):  # one turn at most: wrap by adding or subtracting the length
        back = np.where(is_closed & (back < 0), back + n_of, np.maximum(back, 0))
        ahead = np.where(is_closed & (ahead >= n_of), ahead - n_of, np.minimum(ahead, n_of - 1))
    else:
        back = np.where(is_closed, back % np.maximum(n_of, 1), np.clip(back, 0, n_of - 1))
        ahead = np.where(is_closed, ahead % np.maximum(n_of, 1), np.clip(ahead, 0, n_of - 1))
    v1 = pts - pts.take(start + back, axis=0)
    v2 = pts.take(start + ahead, axis=0) - pts
    # Turning by more than the corner angle: cos(turn) < cos(corner angle); the
    # angle itself (arctan2) is only needed at the sharp points.
    # (Products written out: the same sums as einsum("ij,ij->i"), at less than half its cost on (n, 2).)
    x1, y1, x2, y2 = v1[:, 0], v1[:, 1], v2[:, 0], v2[:, 1]
    dot = x1 * x2 + y1 * y2
    norms = np.sqrt((x1 * x1 + y1 * y1) * (x2 * x2 + y2 * y2))
    sharp = (dot < math.cos(math.radians(params.corner_angle_deg)) * norms) & (n_of >= 3)
    if not np.any(sharp):
        none = np.zeros(0, dtype=np.int64)
        return CornerPieces(np.zeros(k, dtype=bool), none, none, np.zeros(1, dtype=np.int64))
    # Runs of sharp points (not crossing chain boundaries); the maximum of each is a corner.
    starts_run = sharp & np.concatenate([[True], ~sharp[:-1] | (chain[1:] != chain[:-1])])
    run_id = np.cumsum(starts_run) - 1
    idx = np.nonzero(sharp)[0]
    a, b = v1[idx], v2[idx]
    angles = np.abs(np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], dot[idx]))
    order = np.lexsort((angles, run_id[idx]))
    last = np.concatenate([run_id[idx][order][1:] != run_id[idx][order][:-1], [True]])
    corners = idx[order][last]
    # Pieces between consecutive corners of a chain, all chains at once: after
    # corner i up to the next corner of its chain (closed: the first corner
    # again, one turn later); open chains also start with the piece before
    # their first corner.
    cc, cl = chain[corners], local[corners]
    new_chain = np.concatenate([[True], cc[1:] != cc[:-1]])
    last = np.concatenate([cc[1:] != cc[:-1], [True]])
    first_local = cl[new_chain][np.cumsum(new_chain) - 1]
    is_closed_c = np.asarray(closed, dtype=bool)[cc]
    ends = np.concatenate([cl[1:], [0]])
    ends[last] = np.where(is_closed_c[last], first_local[last] + lengths[cc[last]], lengths[cc[last]])
    lead = new_chain & ~is_closed_c
    piece_chain = np.concatenate([cc[lead], cc])
    piece_start = np.concatenate([np.zeros(int(lead.sum()), dtype=np.int64), cl + 1])
    piece_len = np.concatenate([cl[lead], ends - cl - 1])
    order = np.lexsort((np.concatenate([np.full(int(lead.sum()), -1), np.arange(len(cc))]), piece_chain))
    piece_chain, piece_start, piece_len = piece_chain[order], piece_start[order], piece_len[order]
    keep = piece_len > 0
    piece_chain, piece_start, piece_len = piece_chain[keep], piece_start[keep], piece_len[keep]
    total = int(piece_len.sum())
    before = np.concatenate([[0], np.cumsum(piece_len)[:-1]])
    along = np.arange(total) + np.repeat(piece_start - before, piece_len)
    index = along % np.repeat(lengths[piece_chain], piece_len)
    broken = np.zeros(k, dtype=bool)
    broken[cc] = True
    return CornerPieces(broken, piece_chain, index, np.concatenate([[0], np.cumsum(piece_len)]))


def line_rms(points: np.ndarray) -> float:
    """RMS distance (px) of ``points`` from their total-least-squares line."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 3:
        return 0.0
    cov = np.cov(pts.T, bias=True)
    return float(math.sqrt(max(np.linalg.eigvalsh(cov)[0], 0.0)))


def line_rms_many(points: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """:func:`line_rms` of many point sets at once (set ``i``: ``points[offsets[i]:offsets[i+1]]``)."""
    pts = np.asarray(points, dtype=np.float64)
    starts = np.asarray(offsets[:-1], dtype=np.int64)
    counts = np.diff(offsets).astype(np.float64)
    if len(starts) == 0:
        return np.zeros(0)
    centre = np.add.reduceat(pts, starts, axis=0) / counts[:, None]
    rel = np.ascontiguousarray((pts - np.repeat(centre, np.diff(offsets), axis=0)).T)  # (2, n): x, y rows
    sxx, syy = np.add.reduceat(rel * rel, starts, axis=1) / counts
    sxy = np.add.reduceat(rel[0] * rel[1], starts) / counts
    lam_min = (sxx + syy) / 2 - np.sqrt(((sxx - syy) / 2) ** 2 + sxy**2)
    return np.where(counts >= 3, np.sqrt(np.maximum(lam_min, 0.0)), 0.0)


def is_straight(points: np.ndarray, params: CurveParams = CurveParams()) -> bool:
    """True when ``points`` lie within ``params.straight_rms`` px RMS of a line."""
    return line_rms(points) < params.straight_rms


def _run_maxima(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Index of the maximum of ``values`` in each run of consecutive True in ``mask``."""
    m = mask.astype(np.int8)
    edges = np.diff(np.concatenate([[0], m, [0]]))
    starts = np.nonzero(edges == 1)[0]
    stops = np.nonzero(edges == -1)[0]
    out = np.empty(len(starts), dtype=np.int64)
    for k, (a, b) in enumerate(zip(starts, stops)):
        out[k] = a + int(np.argmax(values[a:b]))
    return out


def _first_visit_runs(edge_map: np.ndarray) -> list[np.ndarray]:
    """Runs of border-follower points visiting a pixel for the first time.

    Returns a list of (n, 2) int arrays of pixel ``(x, y)``, each ordered
    along the curve.
    """
    contours, _ = cv2.findContours(edge_map, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return []
    lengths = np.array([len(c) for c in contours])
    pts = np.concatenate(contours).reshape(-1, 2)
    lin = pts[:, 1] * edge_map.shape[1] + pts[:, 0]
    order = np.arange(len(lin), dtype=np.int32)
    # First visit of each pixel: a scratch map, set only where the points fall.
    first = scratch("curves.first", (edge_map.size,), np.int32)
    first[lin] = len(lin)
    np.minimum.at(first, lin, order)
    keep = first[lin] == order
    # A run breaks where "kept" switches or a new contour begins.
    breaks = np.empty(len(lin), dtype=bool)
    breaks[0] = True
    np.logical_not(keep[:-1], out=breaks[1:])
    breaks[np.cumsum(lengths[:-1])] = True
    start_idx = np.nonzero(keep & breaks)[0]
    kept_idx = np.nonzero(keep)[0]
    # Runs are consecutive among the kept points: each starts where its first point is.
    bounds = np.append(np.searchsorted(kept_idx, start_idx), len(kept_idx))
    ordered = pts.take(kept_idx, axis=0)
    return [ordered[bounds[k] : bounds[k + 1]] for k in range(len(start_idx))]


def _join_touching_runs(runs: list[np.ndarray]) -> list[tuple[np.ndarray, bool]]:
    """Join runs whose end pixels touch exactly one other end; flag closed loops.

    Returns ``(pixels, closed)`` pairs.  Two run ends are joined when each is
    8-adjacent to the other and to no third run end.  A run whose own two
    ends touch (and that has more than 2 pixels) is closed.
    """
    if not runs:
        return []
    lengths = np.array([len(r) for r in runs])
    first = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    # End 2k: start of run k, 2k+1: its stop.
    ends = np.concatenate(runs)[np.column_stack([first, first + lengths - 1]).ravel()]
    run_of_end = np.arange(len(ends)) // 2
    pairs = _touching_end_pairs(ends)
    a, b = pairs[:, 0], pairs[:, 1]
    same_run = run_of_end[a] == run_of_end[b]
    # A run's own two ends touching marks a loop, not a join.
    loops = same_run & (lengths[run_of_end[a]] > 2)
    closed_runs = np.zeros(len(runs), dtype=bool)
    closed_runs[run_of_end[a[loops]]] = True
    a, b = a[~same_run], b[~same_run]
    degree = np.bincount(a, minlength=len(ends))
    partner = np.full(len(ends), -1, dtype=np.int64)
    single = degree[a] == 1
    partner[a[single]] = b[single]
    mutual = (partner >= 0) & (partner[np.maximum(partner, 0)] == np.arange(len(ends)))
    partner = np.where(mutual, partner, -1)

    out: list[tuple[np.ndarray, bool]] = []
    # The walk below looks single entries up: Python lists do that several times faster than arrays.
    partner, run_of_end, closed_runs = partner.tolist(), run_of_end.tolist(), closed_runs.tolist()
    used = [False] * len(runs)
    for r in range(len(runs)):
        if used[r]:
            continue
        if closed_runs[r]:
            used[r] = True
            out.append((runs[r], True))
            continue
        # Walk to one end of the path of joined runs, then collect it.
        start_run, entry_end = r, 2 * r
        seen = {r}
        while partner[entry_end] >= 0:
            prev_run = run_of_end[partner[entry_end]]
            if prev_run in seen or used[prev_run]:  # a run already in a curve (a closed one) is not walked into
                break
            seen.add(prev_run)
            entry_end = partner[entry_end] ^ 1  # the far end of prev_run
            start_run = prev_run
        # entry_end is the free end of start_run; traverse from it.
        pieces = []
        run, end = start_run, entry_end
        loop = False
        while True:
            used[run] = True
            pieces.append(runs[run] if end % 2 == 0 else runs[run][::-1])
            nxt = partner[end ^ 1]
            if nxt < 0:
                break
            if used[run_of_end[nxt]]:
                loop = run_of_end[nxt] == start_run
                break
            run, end = run_of_end[nxt], nxt
        out.append((np.concatenate(pieces), bool(loop)))
    return out


def _touching_end_pairs(ends: np.ndarray) -> np.ndarray:
    """(p, 2) index pairs ``(i, j)``, ``i != j``, of 8-adjacent or coincident end pixels.

    Up to :data:`_ALL_PAIRS_MAX` ends, all pairs are compared at once;
    beyond, each end's 3x3 neighbourhood is looked up in the sorted end
    pixels (one ``searchsorted`` per offset).  The pairs come in no
    particular order.
    """
    if len(ends) <= _ALL_PAIRS_MAX:
        ex, ey = ends[:, 0].astype(np.int64), ends[:, 1].astype(np.int64)
        near = (np.abs(ex[:, None] - ex[None, :]) <= 1) & (np.abs(ey[:, None] - ey[None, :]) <= 1)
        np.fill_diagonal(near, False)
        return np.column_stack(np.nonzero(near))
    key_x = ends[:, 0].astype(np.int64) + 1
    key_y = ends[:, 1].astype(np.int64) + 1
    width = int(key_x.max()) + 2
    keys = key_y * width + key_x
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    found_a: list[np.ndarray] = []
    found_b: list[np.ndarray] = []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            probe = keys + dy * width + dx
            lo = np.searchsorted(sorted_keys, probe, side="left")
            hi = np.searchsorted(sorted_keys, probe, side="right")
            # Several ends may share a pixel (a one-pixel run): take them all.
            for k in range(int((hi - lo).max(initial=0))):
                hit = lo + k < hi
                found_a.append(np.nonzero(hit)[0])
                found_b.append(order[(lo + k)[hit]])
    a = np.concatenate(found_a) if found_a else np.zeros(0, dtype=np.int64)
    b = np.concatenate(found_b) if found_b else np.zeros(0, dtype=np.int64)
    distinct = a != b
    return np.column_stack([a[distinct], b[distinct]])


# Most ends compared all against all in _touching_end_pairs (a 512 x 512 boolean table).
_ALL_PAIRS_MAX = 512


def _pack(chains: list[np.ndarray], closed: list[bool]) -> CurveChains:
    lengths = np.array([len(c) for c in chains], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    index = np.concatenate(chains).astype(np.int32) if chains else np.zeros(0, dtype=np.int32)
    return CurveChains(edgel_index=index, offsets=offsets, closed=np.array(closed, dtype=bool))
