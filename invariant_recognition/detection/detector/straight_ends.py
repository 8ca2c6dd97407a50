"""Exact ellipses hidden in general curves that run on along a straight edge.

An outline cut by the straight edge of a nearer card is linked, where the
two meet at an obtuse angle (no corner), into one chain with that edge: the
chain as a whole is a general curve although most of it is an elliptic
arc.  :func:`trim_straight_ends` cuts straight runs off both ends of the
general curves and keeps what is left when it is an exact conic.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..fitting import fit_conics
from ..curves import line_rms_many
from .builder import Builder

if TYPE_CHECKING:
    from .params import DetectorParams

__all__ = ["trim_straight_ends", "straight_end_lengths"]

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
# A straight run at an end may begin this many windows in from it.
_END_SLACK = 2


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
    for s in np.nonzero(n_win)[0].tolist():
        flags = straight[first_win[s] : first_win[s] + n_win[s]]
        head[s] = _straight_run(flags)
        tail[s] = _straight_run(flags[::-1])
    return head, tail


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
    measured).  The arc evidence of :class:`DetectorParams` is checked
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
    if not cut:
        return
    sets = [s for _, s in cut]
    s_off = np.concatenate([[0], np.cumsum([len(s) for s in sets])]).astype(np.int64)
    flat = np.concatenate(sets)
    bent = line_rms_many(pos.take(flat, axis=0), s_off) >= params.curves.straight_rms
    fits = fit_conics(pos.take(flat, axis=0), s_off, params.fit, covariance=False, screen=True)
    ok = np.nonzero(fits.exact(params.fit) & bent)[0]
    if len(ok) == 0:
        return
    replaced = [general[cut[r][0]] for r in ok.tolist()]
    builder.fits = [e for e in builder.fits if not any(e is x for x in replaced)]
    for e in replaced:
        builder.edgel_curve[builder.curves[e.curve_id]] = -1  # the cut-off ends belong to no curve
    builder.add_many([sets[r] for r in ok.tolist()], fits, ok, "exact")
