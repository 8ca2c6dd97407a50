"""Photometric refinement of ellipses whose surroundings change along the edge (a glass over clutter).

:mod:`.ellipse_refinement` fits each edge as a blurred step between two
grey levels that hold all along it: a disc printed on a card.  The edges
of a see-through object do not look like that.  A glass seen from above
shows its rim as a thin line (the top of the wall, darker or brighter than
what is around it: two nearby edges of opposite contrast) and its liquid
surface as a step between the liquid and whatever lies beyond it: the
glass's inner wall, the table or clutter seen through the glass, or the
rim itself where the rim hides the liquid's edge.  The surface of the
object is one grey level; what is seen past it changes along the edge.

The model keeps the blurred ellipse ``B_e`` of :mod:`.ellipse_refinement`
(an ideal filled ellipse convolved with a Gaussian of sigma ``s``, px) and
lets the levels vary along each edge::

    I(q) = g_0(phi_0(q)) + sum_e c_e(phi_e(q)) B_e(q)

``phi_e(q)`` is the angle of pixel ``q`` about ellipse ``e`` (in its
normalised axes), and ``g_0`` and each contrast ``c_e`` are piecewise
linear in that angle, :data:`LEVEL_NODES` nodes round the ellipse, with a
weak pull (:data:`SMOOTHNESS`) between neighbouring nodes so that a part of
the band with no pixels takes its neighbours' levels.  A rim line is the
annulus between two nested edges fitted together (the group of
:func:`.ellipse_refinement.refine_ellipses`): each keeps its own contrast,
so the line's inside and outside may both be clutter.  Where an edge is
hidden (the liquid behind the rim) or runs against a background of its
own grey, its contrast there comes out near 0 and that part of it adds
nothing to its position.  An edge that crosses the fitted one is an
occlusion (one surface in front of the other), where the sum of shares is
not the image: it is not fitted with it; its pixels within the band's
reach are left out.  Levels enter linearly and are started by linear
least squares at the given geometry; then Levenberg-Marquardt on all of
``s``, the ellipses and the levels, robustly weighted as in
:mod:`.ellipse_refinement` (Huber, then Tukey's biweight once the fit has
settled).  An ellipse whose fit does not converge, moves further than
:attr:`.ellipse_refinement.RefineParams.max_shift_px`, has a blur outside
:data:`.ellipse_refinement.BLUR_RANGE_PX`, too little contrast (the RMS of
its contrast over its band, grey levels) or a residual that is no pixel
noise for that contrast is not refined (None).

Coordinates as in :mod:`.ellipse_refinement` (pixel centres at integer
coordinates; undistorted pixels when the camera has distortion).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..camera import Intrinsics
from ..conic import Ellipse
from .ellipse_refinement import (
    BLUR_RANGE_PX,
    RefinedEllipse,
    RefineParams,
    _band,
    _boundary_move,
    _boundary_points,
    _distance,
    _groups,
    _refined,
    _robust_weights,
    _share,
)

__all__ = ["LEVEL_NODES", "SMOOTHNESS", "refine_over_clutter", "crosses"]

#: Nodes of the piecewise-linear levels round each ellipse (every 22.5 degrees of its normalised angle).
LEVEL_NODES = 16
#: Weight of the pull between neighbouring level nodes, in pixels' worth of residual weight each.
SMOOTHNESS = 0.3
#: Boundary points compared when asking whether two ellipses cross.
_CROSS_SAMPLES = 96
_SETTLED_PX = 0.05  # a step moving the boundary less than this (px) ends the soft (Huber) weighting
_REWEIGHTS = 2  # times Tukey's weights are set again at a converged fit


def crosses(first: Ellipse, second: Ellipse) -> bool:
    """Whether the boundaries of two ellipses cross (each has points on both sides of the other)."""
    for a, b in ((first, second), (second, first)):
        d = _distance(_boundary_points(a, _CROSS_SAMPLES), b)
        if float(d.min()) < 0.0 < float(d.max()):
            return True
    return False


def refine_over_clutter(
    image: np.ndarray,
    ellipses: Sequence[Ellipse | None],
    params: RefineParams = RefineParams(),
    intrinsics: Intrinsics | None = None,
    neighbours: Sequence[Ellipse] = (),
) -> list[RefinedEllipse | None]:
    """Each of ``ellipses`` fitted to ``image`` with levels that vary along its edges (module docstring).

    Arguments and result as :func:`.ellipse_refinement.refine_ellipses`:
    ``image`` (h, w) grey, ``ellipses`` and ``neighbours`` px (the frame's
    other edges); None where an ellipse is not refined.  Each is fitted with
    the edges near it that do not cross it (at most
    :data:`.ellipse_refinement.MAX_GROUP`); crossing ones and the rest keep
    their pixels out.  ``RefinedEllipse.contrast`` is the RMS of its
    contrast over its band pixels.  Raises :class:`InputError` as
    :func:`.ellipse_refinement.checked_image`.
    """
    grey, groups = _groups(image, ellipses, params, intrinsics, neighbours)
    out: list[RefinedEllipse | None] = []
    for e, group in zip(ellipses, groups):
        if e is None or group is None:
            out.append(None)
            continue
        members, apart = group
        crossing = [m for m in members[1:] if crosses(m, e)]
        members = [m for m in members if not any(m is c for c in crossing)]
        band = _band(grey, members, apart + crossing, params, intrinsics)
        out.append(None if band is None else _fit(*band, members, params))
    return out


def _node_weights(xy: np.ndarray, e: Ellipse) -> np.ndarray:
    """(n, LEVEL_NODES) weights of the piecewise-linear levels round ``e`` at ``xy``: two per pixel, summing to 1."""
    c, s = math.cos(e.theta), math.sin(e.theta)
    dx, dy = xy[:, 0] - e.cx, xy[:, 1] - e.cy
    u, v = (c * dx + s * dy) / e.a, (-s * dx + c * dy) / e.b
    t = (np.arctan2(v, u) % (2.0 * math.pi)) * (LEVEL_NODES / (2.0 * math.pi))
    below = np.floor(t)
    frac = t - below
    k = below.astype(int) % LEVEL_NODES
    rows = np.arange(len(xy))
    w = np.zeros((len(xy), LEVEL_NODES))
    w[rows, k] = 1.0 - frac
    w[rows, (k + 1) % LEVEL_NODES] += frac
    return w


def _smoothness(m: int) -> np.ndarray:
    """Rows ``sqrt(SMOOTHNESS) (x_k - x_k+1)`` over the level nodes of ``g_0`` and each member's contrast."""
    n = LEVEL_NODES
    rows = np.zeros(((m + 1) * n, (m + 1) * n))
    root = math.sqrt(SMOOTHNESS)
    for block in range(m + 1):
        for k in range(n):
            rows[block * n + k, block * n + k] = root
            rows[block * n + k, block * n + (k + 1) % n] = -root
    return rows


class _Model:
    """The grey levels of one group at its band pixels, for parameters ``p`` = (s, per member cx, cy, a, b,
    theta, then the LEVEL_NODES nodes of g_0, then each member's LEVEL_NODES contrast nodes)."""

    def __init__(self, xy: np.ndarray, members: list[Ellipse]) -> None:
        self.xy = xy
        self.m = len(members)
        self.weights = [_node_weights(xy, e) for e in members]
        self.levels = slice(1 + 5 * self.m, 1 + 5 * self.m + (self.m + 1) * LEVEL_NODES)

    def __call__(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n, m, nodes = len(self.xy), self.m, LEVEL_NODES
        geometry = p[1:1 + 5 * m].reshape(m, 5)
        base = p[self.levels][:nodes]
        contrasts = p[self.levels][nodes:].reshape(m, nodes)
        share, d_geom, d_s = _share(np.tile(self.xy, (m, 1)), np.repeat(geometry, n, axis=0), np.full(n * m, p[0]))
        assert d_geom is not None and d_s is not None
        share = share.reshape(m, n)
        local = np.stack([w @ c for w, c in zip(self.weights, contrasts)])  # (m, n) contrast at each pixel
        value = self.weights[0] @ base + np.sum(local * share, axis=0)
        jac = np.empty((n, len(p)))
        jac[:, 0] = np.sum(local * d_s.reshape(m, n), axis=0)
        d_geom = d_geom.reshape(m, n, 5)
        start = self.levels.start
        jac[:, start:start + nodes] = self.weights[0]
        for k in range(m):
            jac[:, 1 + 5 * k:6 + 5 * k] = local[k][:, None] * d_geom[k]
            jac[:, start + nodes * (k + 1):start + nodes * (k + 2)] = self.weights[k] * share[k][:, None]
        return value, jac


def _fit(xy: np.ndarray, values: np.ndarray, members: list[Ellipse], params: RefineParams) -> RefinedEllipse | None:
    """Levenberg-Marquardt of one group with varying levels; the first member's result, or None."""
    m = len(members)
    model = _Model(xy, members)
    p = np.zeros(model.levels.stop)
    p[0] = params.initial_blur_px
    for k, e in enumerate(members):
        p[1 + 5 * k:6 + 5 * k] = (e.cx, e.cy, e.a, e.b, e.theta)
    prior = _smoothness(m)
    prior_jac = np.zeros((len(prior), len(p)))
    prior_jac[:, model.levels] = prior
    _, jac = model(p)  # the levels enter linearly: least squares at the given geometry and blur
    lhs = np.vstack([jac[:, model.levels], prior])
    p[model.levels] = np.linalg.lstsq(lhs, np.concatenate([values, np.zeros(len(prior))]), rcond=None)[0]
    start = p.copy()

    def evaluate(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        value, jacobian = model(q)
        return value - values, jacobian, prior @ q[model.levels]

    resid, jac, pulls = evaluate(p)
    hard = False
    reweights = 0
    weights = _robust_weights(resid, params.outlier_scales, hard)
    cost = float(weights @ (resid * resid) + pulls @ pulls)
    damping = 1e-3
    converged = False
    done = 0
    for done in range(1, 2 * params.iterations + 1):
        wj = jac * weights[:, None]
        jtj = wj.T @ jac + prior_jac.T @ prior_jac
        jtr = wj.T @ resid + prior_jac.T @ pulls
        try:
            step = -np.linalg.solve(jtj + damping * np.diag(np.maximum(np.diag(jtj), 1e-9)), jtr)
        except np.linalg.LinAlgError:
            return None
        trial = p + step
        trial[0] = min(max(trial[0], 0.5 * BLUR_RANGE_PX[0]), 2.0 * BLUR_RANGE_PX[1])
        axes = trial[1:1 + 5 * m].reshape(m, 5)
        axes[:, 2:4] = np.maximum(axes[:, 2:4], 1e-3)
        t_resid, t_jac, t_pulls = evaluate(trial)
        t_cost = float(weights @ (t_resid * t_resid) + t_pulls @ t_pulls)
        move = _move(trial - p, p, m)
        if t_cost <= cost:
            p, resid, jac, pulls = trial, t_resid, t_jac, t_pulls
            damping *= 0.3
            if hard and move < params.tolerance_px:
                if reweights == _REWEIGHTS:
                    converged = True
                    break
                reweights += 1
            elif not hard:
                hard = move < _SETTLED_PX
            weights = _robust_weights(resid, params.outlier_scales, hard)
            cost = float(weights @ (resid * resid) + pulls @ pulls)
        else:
            damping *= 10.0
            if damping > 1e6 or (hard and move < params.tolerance_px):
                converged = hard
                break
    s = float(p[0])
    cx, cy, a, b, th = p[1:6]
    contrast = math.sqrt(float(np.mean((model.weights[0] @ p[model.levels][LEVEL_NODES:2 * LEVEL_NODES]) ** 2)))
    weighted_rms = math.sqrt(float(weights @ (resid * resid)) / max(float(weights.sum()), 1e-12))
    ok = (converged and contrast >= params.min_contrast and weighted_rms <= params.max_residual_share * contrast
          and BLUR_RANGE_PX[0] <= s <= BLUR_RANGE_PX[1] and bool(np.all(p[1:1 + 5 * m].reshape(m, 5)[:, 2:4] > 0))
          and _move(p - start, start, 1) <= params.max_shift_px
          and _move(p - start, start, m) <= 2.0 * params.max_shift_px)
    if not ok:
        return None
    return _refined(cx, cy, a, b, th, contrast, s, resid, len(values), done)


def _move(step: np.ndarray, p: np.ndarray, m: int) -> float:
    """:func:`.ellipse_refinement._boundary_move` for this module's parameter layout (no levels between)."""
    def layout(q: np.ndarray) -> np.ndarray:
        out = np.zeros(2 + 6 * m)
        out[2:].reshape(m, 6)[:, :5] = q[1:1 + 5 * m].reshape(m, 5)
        return out
    return _boundary_move(layout(step), layout(p), m)
