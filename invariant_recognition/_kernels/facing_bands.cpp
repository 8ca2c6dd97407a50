// Compiled kernel of invariant_recognition.detection.detector.curvature: the
// edge of another conic facing each conic point across a narrow band.
//
// The numpy code of curvature.facing_bands is the reference; it prepares the
// conics' boxes, coefficients, normals and polarities, and this file does the
// per-point part the same way (the same expressions in the same order, no
// fused multiply-adds, see setup.py): for every point of conic i and every
// conic j whose box (grown by the reach) overlaps i's and holds the point, the
// crossing of j nearest along the point's normal; of those with |t| in
// [min_px, reach], the nearest (the first partner on ties) decides: the point
// faces a band when the band between the two edges has the other polarity
// than their sides.  numpy materialises every (point, partner) row, tens of
// thousands a cluttered frame, through a dozen temporaries.
//
// Layouts (C order): pts, normals, gradients (n, 2) float64 (normals: unit
// conic normals at the points, gradients: image gradients there); offsets
// (k + 1,) int64 (conic i: points offsets[i] to offsets[i + 1]); coef (k, 6)
// float64 q11, q12, q22, l1, l2, f of x^T C x; polarity (k,) +-1; lo, hi
// (k, 2) boxes of the conics' points; pairs (p, 2) int64 (i, j) of conics
// whose grown boxes overlap, ordered by i then j.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>

namespace py = pybind11;

namespace {

using Doubles = py::array_t<double, py::array::c_style | py::array::forcecast>;
using Longs = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;

void check_rows(const py::array& a, py::ssize_t rows, py::ssize_t columns, const char* what) {
  if (a.ndim() != 2 || a.shape(1) != columns || (rows >= 0 && a.shape(0) != rows))
    throw std::invalid_argument(std::string(what) + " must be an (" + (rows >= 0 ? std::to_string(rows) : "n") +
                                ", " + std::to_string(columns) + ") array");
}

// Signed t of the crossing of the conic nearest to (x, y) + t (u, v); NaN: none (curvature._nearest_crossings).
inline double nearest_crossing(const double* q, double x, double y, double u, double v) {
  const double q11 = q[0], q12 = q[1], q22 = q[2], l1 = q[3], l2 = q[4], f = q[5];
  const double a = q11 * u * u + 2 * q12 * u * v + q22 * v * v;
  const double b = 2 * (u * (q11 * x + q12 * y + l1) + v * (q12 * x + q22 * y + l2));
  const double c = q11 * x * x + 2 * q12 * x * y + q22 * y * y + 2 * (l1 * x + l2 * y) + f;
  const double disc = b * b - 4 * a * c;
  if (!(disc >= 0 && std::abs(a) > 0)) return std::numeric_limits<double>::quiet_NaN();
  const double root = std::sqrt(disc);
  const double t1 = (-b - root) / (2 * a), t2 = (-b + root) / (2 * a);
  return std::abs(t1) <= std::abs(t2) ? t1 : t2;
}

// facing(pts, normals, gradients, offsets, coef, polarity, lo, hi, pairs, reach, min_px) -> (n,) t px or NaN.
py::array_t<double> facing(Doubles pts, Doubles normals, Doubles gradients, Longs offsets, Doubles coef,
                           Doubles polarity, Doubles lo, Doubles hi, Longs pairs, double reach, double min_px) {
  check_rows(pts, -1, 2, "pts");
  const py::ssize_t n = pts.shape(0);
  check_rows(normals, n, 2, "normals");
  check_rows(gradients, n, 2, "gradients");
  if (offsets.ndim() != 1 || offsets.shape(0) < 1) throw std::invalid_argument("offsets must be a (k + 1,) array");
  const py::ssize_t k = offsets.shape(0) - 1;
  check_rows(coef, k, 6, "coef");
  check_rows(lo, k, 2, "lo");
  check_rows(hi, k, 2, "hi");
  if (polarity.ndim() != 1 || polarity.shape(0) != k) throw std::invalid_argument("polarity must be a (k,) array");
  check_rows(pairs, -1, 2, "pairs");
  const std::int64_t* O = offsets.data();
  if (O[0] != 0 || O[k] != n) throw std::invalid_argument("offsets must run from 0 to the number of points");
  for (py::ssize_t i = 0; i < k; ++i)
    if (O[i + 1] < O[i]) throw std::invalid_argument("offsets must not decrease");
  const py::ssize_t p = pairs.shape(0);
  const std::int64_t* PR = pairs.data();
  for (py::ssize_t r = 0; r < p; ++r)
    if (PR[2 * r] < 0 || PR[2 * r] >= k || PR[2 * r + 1] < 0 || PR[2 * r + 1] >= k)
      throw std::invalid_argument("pairs must name conics 0 to k - 1");
  const double* P = pts.data();
  const double* N = normals.data();
  const double* G = gradients.data();
  const double* C = coef.data();
  const double* S = polarity.data();
  const double* LO = lo.data();
  const double* HI = hi.data();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  py::array_t<double> result(n);
  double* out = result.mutable_data();
  for (py::ssize_t q = 0; q < n; ++q) out[q] = nan;
  py::ssize_t r = 0;
  while (r < p) {
    const std::int64_t i = PR[2 * r];
    py::ssize_t r_end = r;
    while (r_end < p && PR[2 * r_end] == i) ++r_end;
    for (std::int64_t q = O[i]; q < O[i + 1]; ++q) {
      const double x = P[2 * q], y = P[2 * q + 1], u = N[2 * q], v = N[2 * q + 1];
      double best = nan, best_abs = std::numeric_limits<double>::infinity();
      std::int64_t best_j = -1;
      for (py::ssize_t s = r; s < r_end; ++s) {
        const std::int64_t j = PR[2 * s + 1];
        if (!(x >= LO[2 * j] - reach && y >= LO[2 * j + 1] - reach && x <= HI[2 * j] + reach &&
              y <= HI[2 * j + 1] + reach))
          continue;
        const double t = nearest_crossing(C + 6 * j, x, y, u, v);
        const double at = std::abs(t);
        if (!(at >= min_px && at <= reach)) continue;
        if (at < best_abs) {
          best_abs = at;
          best = t;
          best_j = j;
        }
      }
      if (best_j < 0) continue;
      const double sign = best > 0 ? 1.0 : -1.0;
      const double dx = sign * u, dy = sign * v;
      const double hx = x + best * u, hy = y + best * v;
      const double* c = C + 6 * best_j;
      const double gx = c[0] * hx + c[1] * hy + c[3], gy = c[1] * hx + c[2] * hy + c[4];
      const double norm = std::hypot(gx, gy);
      const double ux = norm > 0 ? gx / norm : 0.0, uy = norm > 0 ? gy / norm : 0.0;
      const double own = G[2 * q] * dx + G[2 * q + 1] * dy;
      const double other = S[best_j] * (ux * dx + uy * dy);
      if (own * other < 0) out[q] = best;
    }
    r = r_end;
  }
  return result;
}

}  // namespace

PYBIND11_MODULE(_band_kernel, m) {
  m.doc() = "Compiled facing edges across narrow bands (invariant_recognition.detection.detector.curvature is the "
            "reference).";
  m.def("facing", &facing, py::arg("pts"), py::arg("normals"), py::arg("gradients"), py::arg("offsets"),
        py::arg("coef"), py::arg("polarity"), py::arg("lo"), py::arg("hi"), py::arg("pairs"), py::arg("reach"),
        py::arg("min_px"),
        "Per point: signed distance (px, along its normal) to a facing edge of another conic across a band, or NaN.");
}
