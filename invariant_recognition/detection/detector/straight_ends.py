"""Exact ellipses hidden in general curves that run on along a straight edge.

An outline cut by the straight edge of a nearer card is linked, where the
two meet at an obtuse angle (no corner), into one chain with that edge: the
chain as a whole is a general curve although most of it is an elliptic
arc.  :func:`trim_straight_ends` cuts straight runs off both ends of the
general curves and keeps what is left when it is an exact conic.  Where the
arc meets an edge at an angle too blunt to be a corner and the chain turns
the other way there, what is left is also cut at those reverse turns; a
piece cut so is kept only near another exact ellipse (:func:`within_reach`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..fitting import ConicFits, fit_conics, geometric_distances
from ..curves import line_rms_many
from .builder import Builder

if TYPE_CHECKING:
    from .params import DetectorParams

__all__ = ["trim_straight_ends", "straight_end_lengths", "closed_complements", "within_reach"]

# A window of this many consecutive edgels is straight when its RMS distance from its best line is below
# _STRAIGHT_RMS px: a card's edge lies within a few hundredths of a px of a line, while an elliptic arc of
# radius of curvature r over w edgels departs from its chord by about w^2 / (27 r) px RMS (0.07 px at
# r = 80 px).
_WINDOW = 12
_STRAIGHT_RMS = 0.07
# An end is straight when its straight windows run on for at least this many edgels from the end.
_MIN_STRAIGHT = 16
# Edgels left out beyond a straight run (px along the chain): where the arc meets the edge, blur bends
# the arc's last edgels toward the edge.
_MARGIN = 4
# Edgels left out at the end of a cut curve that is not straight.
_END_TRIM = 4
# Least turning angle (degrees, between chords corner_span edgels long) against a curve's own turning
# at which it is cut (see _reverse_turn_pieces).
_REVERSE_TURN_DEG = 15.0
# A piece cut at a reverse turn is kept only when an exact ellipse already found has its centre within
# this many times the sum of the two semi-major axes, the other's counted at most as long as the piece's
# (dimensionless): an occluder's edge cuts one conic of a label, whose other conics lie that close for
# their size (the reach within which conics are paired for recognition), while a lone disk on a post (a
# round sign on its pole, which the same cut finds) has none; a large ellipse far off is no such context.
_REVERSE_CUT_REACH = 3.5
# A straight run at an end may begin this many windows in from it.
_END_SLACK = 2
# A chain whose ends lie within this many px of each other is a closed loop (two diagonal steps, with a margin).
_CLOSED_GAP_PX = 3.0
# Least share of a closed loop's edgels the piece left by its straight runs keeps (see closed_complements).
_MIN_LOOP_SHARE = 0.5
# Distance (px) from a straight run's line within which the edgels beside it are taken as the run's.
_LINE_REACH_PX = 0.5
# Where an arc meets a nearer card's edge (a T-junction), blur bends its last edgels toward that edge over
# several px: a cut piece that is not exact loses, in up to _BENT_ROUNDS rounds (until its ends hold to its
# refit, exact or not), the edgels at either end further than _BENT_SIGMAS robust sigmas (1.4826 times the median absolute residual, at least _BENT_FLOOR_PX)
# from its fit, at most _MAX_BENT_SHARE of the piece at each end; pieces whose fit leaves more than
# _MAX_BENT_RMS px of RMS are no bent arc.
_BENT_ROUNDS = 4
_BENT_SIGMAS = 3.0
_BENT_FLOOR_PX = 0.15
_MAX_BENT_SHARE = 0.15
_MAX_BENT_RMS = 1.5


def straight_end_lengths(points: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per set, how many edgels at its head and at its tail lie on straight runs (0: the end is not straight).

    ``points``: (n, 2) positions (px) of the sets end to end, in order
    along their curves; ``offsets``: (k + 1,).  A run counts only when it
    is at least ``_MIN_STRAIGHT`` edgels long; the lengths include
    ``_MARGIN`` edgels beyond it.
    """
    counts = np.diff(offsets)
    k = len(counts)
    head = np.zeros(k, dtype=np.int64)
    tail = np.zeros(k, dtype=np.int64)
    # Windows of every set, as (start, start + _WINDOW) index ranges within the flat array.
    n_win = np.maximum(counts - _WINDOW + 1, 0)
    if n_win.sum() == 0:
        return head, tail
    owner = np.repeat(np.arange(k), n_win)
    local = np.arange(int(n_win.sum())) - np.repeat(np.cumsum(n_win) - n_win, n_win)
    starts = offsets[:-1][owner] + local
    win_idx = (starts[:, None] + np.arange(_WINDOW)[None, :]).ravel()
    win_off = np.arange(len(starts) + 1, dtype=np.int64) * _WINDOW
    straight = line_rms_many(points.take(win_idx, axis=0), win_off) < _STRAIGHT_RMS
    first_win = np.cumsum(n_win) - n_win
    some = np.nonzero(n_win)[0]
    head[some] = _straight_runs(straight, first_win[some], n_win[some], forward=True)
    tail[some] = _straight_runs(straight, first_win[some], n_win[some], forward=False)
    return head, tail


def _straight_runs(flags: np.ndarray, first: np.ndarray, count: np.ndarray, forward: bool) -> np.ndarray:
    """:func:`_straight_run` of many sets at once, from their heads (``forward``) or their tails.

    ``flags``: window flags of all sets end to end; set ``i`` has
    ``count[i]`` >= 1 of them from ``first[i]``.
    """
    n = len(flags)
    if not forward:  # a set's tail read backwards is the head of the reversed array
        flags = flags[::-1]
        first = n - (first + count)
    # Where each True run starting at a flag stops: the next False flag or the set's end.
    stops = np.union1d(np.nonzero(~flags)[0], first + count)
    # The run may begin up to _END_SLACK windows in: the first straight window there.
    begin = np.full(len(first), -1, dtype=np.int64)
    for j in range(_END_SLACK, -1, -1):
        at = first + j
        ok = (j < count) & flags[np.minimum(at, n - 1)]
        begin[ok] = j
    found = begin >= 0
    start = first + np.maximum(begin, 0)
    run = stops[np.searchsorted(stops, start, side="right")] - start  # (where found, flags[start] is True)
    out = begin + run + _WINDOW - 1 + _MARGIN
    return np.where(found & (run + _WINDOW - 1 >= _MIN_STRAIGHT), out, 0)


def _straight_run(flags: np.ndarray) -> int:
    """Edgels from the start of a set's window flags (straight or not) to ``_MARGIN`` past its straight run.

    The run may begin up to ``_END_SLACK`` windows in (the chain's last
    edgels, where it ends on the edge, are noisier); 0 when it is shorter
    than ``_MIN_STRAIGHT`` edgels.
    """
    begun = np.nonzero(flags[: _END_SLACK + 1])[0]
    if len(begun) == 0:
        return 0
    first = int(begun[0])
    rest = flags[first:]
    run = len(rest) if rest.all() else int(np.argmin(rest))
    if run + _WINDOW - 1 < _MIN_STRAIGHT:
        return 0
    return first + run + _WINDOW - 1 + _MARGIN


def trim_straight_ends(builder: Builder, params: DetectorParams) -> None:
    """Replace general curves that are exact conics once their straight ends are cut off.

    A general curve (``kind`` other than ``exact``) with a straight run at
    one end or both (:func:`straight_end_lengths`) is cut to what lies
    between them; when that is at least ``params.curves.min_length``
    edgels long, not straight, and its screened conic fit is exact, it
    replaces the general curve as an exact conic (fitted to the edgels as
    measured).  The pieces of the cut curve between its reverse turns
    (:func:`_reverse_turn_pieces`) are candidates too, and, of a closed
    curve with no straight end, the rest of the loop without its straight
    runs (:func:`closed_complements`); a candidate that is not exact is cut
    back at ends that bend off its fit (``_BENT_ROUNDS``).  Those pieces,
    and the cut-back ones, are kept only within reach of an exact ellipse
    already found (:func:`within_reach`: an occluder cuts one conic of a
    label, whose others lie near; a blob of clutter has lobes of any
    shape); of a curve's exact candidates the longest is kept.  The arc evidence of :class:`DetectorParams` is checked
    afterwards with every exact ellipse's.
    """
    min_len = params.curves.min_length
    general = [e for e in builder.fits if e.kind != "exact" and len(builder.curves[e.curve_id]) >= min_len]
    if not general:
        return
    curves = [builder.curves[e.curve_id] for e in general]
    offsets = np.concatenate([[0], np.cumsum([len(c) for c in curves])]).astype(np.int64)
    pos = builder.positions
    head, tail = straight_end_lengths(pos.take(np.concatenate(curves), axis=0), offsets)
    # The other end of a curve cut at one end is often the arc's other meeting with the edge (at a
    # corner): it loses its last _END_TRIM edgels too.
    head = np.where(tail > 0, np.maximum(head, _END_TRIM), head)
    tail = np.where(head > 0, np.maximum(tail, _END_TRIM), tail)
    cut = [(n, c[h : len(c) - t]) for n, (c, h, t) in enumerate(zip(curves, head.tolist(), tail.tolist()))
           if (h or t) and len(c) - h - t >= min_len]
    # A closed outline cut by a nearer card's edge: the straight run lies inside the chain; what is left is the
    # rest of the loop, read on across the chain's start.
    at_ends = len(cut)
    cut += [(n, c) for n in range(len(curves)) if not (head[n] or tail[n])
            for c in closed_complements(curves[n], pos, min_len)]
    # Each cut curve, and the pieces of it between reverse turns: candidates, one round of fits.  Those that
    # are more than a curve less its straight ends need the context of another ellipse (within_reach).
    cands: list[tuple[int, np.ndarray]] = []
    contextual: list[bool] = []
    for k, (n, c) in enumerate(cut):
        cands.append((n, c))
        pieces = [(n, piece) for piece in _reverse_turn_pieces(c, pos, params.curves.corner_span)
                  if len(piece) >= min_len]
        cands += pieces
        contextual += [k >= at_ends] + [True] * len(pieces)
    if not cands:
        return
    sets = [s for _, s in cands]
    s_off = np.concatenate([[0], np.cumsum([len(s) for s in sets])]).astype(np.int64)
    flat = np.concatenate(sets)
    bent = line_rms_many(pos.take(flat, axis=0), s_off) >= params.curves.straight_rms
    fits = fit_conics(pos.take(flat, axis=0), s_off, params.fit, covariance=False, screen=True)
    before = [len(c) for c in sets]
    sets, fits = _trim_bent_ends(sets, fits, pos, params)
    trimmed = np.array([len(c) < n for c, n in zip(sets, before)], dtype=bool)
    good = fits.exact(params.fit) & bent
    rev = np.nonzero(good & (np.array(contextual) | trimmed))[0]
    if len(rev):
        found = [e.ellipse for e in builder.fits if e.kind == "exact"]
        good[rev] = within_reach(builder.ellipses(fits, rev), np.array(found).reshape(-1, 5))
    # Per general curve, its longest exact candidate.
    best: dict[int, int] = {}
    for r in np.nonzero(good)[0].tolist():
        n = cands[r][0]
        if n not in best or len(sets[r]) > len(sets[best[n]]):
            best[n] = r
    if not best:
        return
    ok = np.array(sorted(best.values()), dtype=np.intp)
    replaced = [general[cands[r][0]] for r in ok.tolist()]
    builder.fits = [e for e in builder.fits if not any(e is x for x in replaced)]
    for e in replaced:
        builder.edgel_curve[builder.curves[e.curve_id]] = -1  # the cut-off ends belong to no curve
    builder.add_many([sets[r] for r in ok.tolist()], fits, ok, "exact")


def closed_complements(curve: np.ndarray, pos: np.ndarray, min_len: int) -> list[np.ndarray]:
    """The pieces of a closed ``curve`` between its straight runs, read cyclically (empty if it is open or
    has none).

    A run is as for :func:`straight_end_lengths` (windows of ``_WINDOW`` edgels within ``_STRAIGHT_RMS``
    px of their line, at least ``_MIN_STRAIGHT`` edgels, ``_MARGIN`` more on each side), here anywhere
    along the loop and followed on while the edgels beside it stay within ``_LINE_REACH_PX`` of its line; pieces shorter than ``min_len`` or than ``_MIN_LOOP_SHARE`` of the loop are left out (a
    card cuts a chord off an outline it leaves mostly visible; the arcs between the straight sides of a
    rounded rectangle are no ellipse's).
    """
    n = len(curve)
    pts = pos.take(curve, axis=0)
    if n < max(_MIN_STRAIGHT, min_len) + _WINDOW or float(np.hypot(*(pts[0] - pts[-1]))) > _CLOSED_GAP_PX:
        return []
    win_idx = ((np.arange(n)[:, None] + np.arange(_WINDOW)[None, :]) % n).ravel()
    straight = line_rms_many(pts[win_idx], np.arange(n + 1, dtype=np.int64) * _WINDOW) < _STRAIGHT_RMS
    if straight.all() or not straight.any():
        return []
    # Window runs, from a window that is not straight (no run wraps past the start of the reading).
    first = int(np.argmin(straight))
    flags = np.concatenate([[0], np.roll(straight, -first).astype(np.int8), [0]])
    starts, stops = np.nonzero(np.diff(flags) == 1)[0], np.nonzero(np.diff(flags) == -1)[0]
    runs = [(a, b) for a, b in zip(starts.tolist(), stops.tolist()) if b - a + _WINDOW - 1 >= _MIN_STRAIGHT]
    if not runs:
        return []
    # Edgels (in the reading from ``first``) each run covers, followed on along its line while they stay within
    # _LINE_REACH_PX of it (a card's low-contrast edge is straight to the windows' test only in parts), with
    # the margins; the pieces between them.
    read = pts[(first + np.arange(n)) % n]
    covered = []
    for a, b in runs:
        lo, hi = a, b + _WINDOW - 1
        centre = read[lo:hi].mean(axis=0)
        direction = np.linalg.svd(read[lo:hi] - centre, full_matrices=False)[2][0]
        off = np.abs((read - centre) @ np.array([-direction[1], direction[0]]))
        while lo > 0 and off[lo - 1] <= _LINE_REACH_PX:
            lo -= 1
        while hi < n and off[hi] <= _LINE_REACH_PX:
            hi += 1
        covered.append((lo - _MARGIN, hi + _MARGIN))
    pieces = []
    for (_, lo), (hi, _) in zip(covered, covered[1:] + [(covered[0][0] + n, 0)]):
        if hi - lo >= max(min_len, _MIN_LOOP_SHARE * n):
            pieces.append(curve[(first + np.arange(lo, hi)) % n])
    return pieces


def _trim_bent_ends(sets: list[np.ndarray], fits: ConicFits, pos: np.ndarray,
                    params: DetectorParams) -> tuple[list[np.ndarray], ConicFits]:
    """``sets`` (edgel indices, in order) and their ``fits``, the pieces that are not exact cut back at ends that
    bend off their fit (see ``_BENT_ROUNDS``), and all refitted where any was cut."""
    sets = list(sets)
    original = [len(s) for s in sets]
    exact = fits.exact(params.fit)
    mats = fits.matrices
    todo = [i for i in range(len(sets)) if not exact[i] and np.all(np.isfinite(mats[i]))
            and fits.rms[i] <= _MAX_BENT_RMS]
    changed = False
    for _ in range(_BENT_ROUNDS):
        cut = []
        for i in todo:
            r = np.abs(geometric_distances(mats[i], pos.take(sets[i], axis=0)))
            limit = max(_BENT_SIGMAS * 1.4826 * float(np.median(r)), _BENT_FLOOR_PX)
            most = int(_MAX_BENT_SHARE * original[i]) - (original[i] - len(sets[i])) // 2
            close = r <= limit
            if not close.any() or most <= 0:
                continue
            head = min(int(np.argmax(close)), most)
            tail = min(int(np.argmax(close[::-1])), most)
            if (head or tail) and len(sets[i]) - head - tail >= params.curves.min_length:
                sets[i] = sets[i][head:len(sets[i]) - tail]
                cut.append(i)
        if not cut:
            break
        changed = True
        offsets = np.concatenate([[0], np.cumsum([len(sets[i]) for i in cut])]).astype(np.int64)
        refit = fit_conics(pos.take(np.concatenate([sets[i] for i in cut]), axis=0), offsets, params.fit,
                           covariance=False, screen=True)
        mats = mats.copy()
        mats[cut] = refit.matrices
        todo = [i for i, mat in zip(cut, refit.matrices) if np.all(np.isfinite(mat))]  # cut on until the ends hold
    if not changed:
        return sets, fits
    offsets = np.concatenate([[0], np.cumsum([len(s) for s in sets])]).astype(np.int64)
    return sets, fit_conics(pos.take(np.concatenate(sets), axis=0), offsets, params.fit, covariance=False, screen=True)


def within_reach(pieces: np.ndarray, found: np.ndarray, exclude: np.ndarray | None = None) -> np.ndarray:
    """(k,) whether an ellipse of ``found`` lies within ``_REVERSE_CUT_REACH`` of each ellipse of ``pieces``.

    ``pieces``, ``found``: (k, 5) and (m, 5) rows ``cx, cy, a, b, theta`` (px; a row with ``b <= 0``
    or NaN, not an ellipse, is never within reach).  Reach: the centres' distance over the sum of the
    two semi-major axes, the found ellipse's counted at most as long as the piece's own.
    ``exclude``: (k, m) bool, the found ellipses not to count for each piece (itself, say).
    """
    pieces = np.asarray(pieces, dtype=np.float64).reshape(-1, 5)
    found = np.asarray(found, dtype=np.float64).reshape(-1, 5)
    usable = found[:, 3] > 0
    found = found[usable]
    if len(found) == 0:
        return np.zeros(len(pieces), dtype=bool)
    gap = np.hypot(pieces[:, None, 0] - found[None, :, 0], pieces[:, None, 1] - found[None, :, 1])
    own = pieces[:, None, 2]
    with np.errstate(invalid="ignore"):
        near = gap <= _REVERSE_CUT_REACH * (own + np.minimum(found[None, :, 2], own))
    if exclude is not None:
        near &= ~np.asarray(exclude, dtype=bool).reshape(len(pieces), -1)[:, usable]
    return near.any(axis=1) & (pieces[:, 3] > 0)


def _reverse_turn_pieces(curve: np.ndarray, pos: np.ndarray, span: int) -> list[np.ndarray]:
    """The pieces of ``curve`` between its reverse turns, each less ``_END_TRIM`` edgels at a cut.

    An elliptic arc turns one way all along; where the chain leaves it
    for an occluder's edge it turns the other way, at an angle too blunt
    to be a corner.  A reverse turn: a run of points whose turning angle
    (between the chords ``span`` edgels back and ahead, as for corners)
    is at least ``_REVERSE_TURN_DEG`` against the curve's own (its median);
    the curve is cut at each run's sharpest point.  Empty when there is
    none.
    """
    n = len(curve)
    if n <= 2 * span:
        return []
    pts = pos.take(curve, axis=0)
    v1 = pts[span:-span] - pts[: -2 * span]
    v2 = pts[2 * span :] - pts[span:-span]
    turn = np.arctan2(v1[:, 0] * v2[:, 1] - v1[:, 1] * v2[:, 0], np.einsum("ij,ij->i", v1, v2))
    # The curve's own sense of turning: its median point's (an arc's many points all turn one way, while
    # the few of a blunt turn away from it, though sharp, can outweigh them in a sum).
    reverse = -np.sign(np.median(turn)) * turn >= np.radians(_REVERSE_TURN_DEG)
    if not reverse.any():
        return []
    flags = np.concatenate([[0], reverse.astype(np.int8), [0]])
    starts, stops = np.nonzero(np.diff(flags) == 1)[0], np.nonzero(np.diff(flags) == -1)[0]
    cuts = [span + a + int(np.argmax(np.abs(turn[a:b]))) for a, b in zip(starts.tolist(), stops.tolist())]
    bounds = [0] + cuts + [n]
    return [curve[lo + (_END_TRIM if lo else 0) : hi - (_END_TRIM if hi < n else 0)]
            for lo, hi in zip(bounds[:-1], bounds[1:]) if hi - lo > 2 * _END_TRIM]
