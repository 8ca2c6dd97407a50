// Compiled kernel of invariant_recognition.detection.detector.needles: the
// area coverage of the pixels of a box by a filled ellipse.
//
// The numpy code of needles._coverage is the reference; this file does the
// same arithmetic per pixel, in the same order (built with -ffp-contract=off,
// so no fused multiply-add rounds differently): the pixel centre in the
// ellipse's scaled axis frame, (u, v) = ((x c + y s) / a, (y c - x s) / b)
// about the centre, r = sqrt(u^2 + v^2); a pixel is wholly in (1) or out (0)
// unless its centre lies within half_diagonal px of the boundary
// (|r - 1| b <= half_diagonal), where the coverage is the share of its
// samples x supersampling x supersampling samples (offsets (k + 0.5) / S - 0.5
// px on each axis) inside the ellipse.  The numpy version makes the whole box's
// arrays, then the edge pixels' samples: tens of array passes per ellipse for
// boxes of a few hundred pixels.
//
// Layout: returns (h, w) float32, row y of the box being image row y0 + y.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cmath>
#include <stdexcept>
#include <vector>

namespace py = pybind11;

namespace {

// coverage(cx, cy, a, b, cos_theta, sin_theta, x0, y0, w, h, supersampling, half_diagonal) -> (h, w) float32.
py::array_t<float> coverage(double cx, double cy, double a, double b, double c, double sn, long x0, long y0,
                            long w, long h, int supersampling, double half_diagonal) {
  if (w < 0 || h < 0) throw std::invalid_argument("the box must have w, h >= 0 px");
  if (supersampling < 1) throw std::invalid_argument("supersampling must be >= 1");
  py::array_t<float> out({static_cast<py::ssize_t>(h), static_cast<py::ssize_t>(w)});
  float* o = out.mutable_data();
  const int S = supersampling;
  std::vector<double> s(S);
  for (int k = 0; k < S; ++k) s[k] = (static_cast<double>(k) + 0.5) / S - 0.5;
  const double count = static_cast<double>(S) * S;
  for (long y = 0; y < h; ++y) {
    const double ys = static_cast<double>(y0 + y) - cy;
    for (long x = 0; x < w; ++x) {
      const double xs = static_cast<double>(x0 + x) - cx;
      const double u = (xs * c + ys * sn) / a;
      const double v = (ys * c - xs * sn) / b;
      const double r = std::sqrt(u * u + v * v);
      float value = r <= 1.0 ? 1.0f : 0.0f;
      if (std::abs(r - 1.0) * b <= half_diagonal) {
        int inside = 0;
        const double px = static_cast<double>(x0 + x), py_ = static_cast<double>(y0 + y);
        for (int j = 0; j < S; ++j) {      // sample row: offset s[j] along y
          for (int i = 0; i < S; ++i) {    // sample column: offset s[i] along x
            const double qx = (px + s[i]) - cx;
            const double qy = (py_ + s[j]) - cy;
            const double qu = (qx * c + qy * sn) / a;
            const double qv = (qy * c - qx * sn) / b;
            inside += (qu * qu + qv * qv <= 1.0);
          }
        }
        value = static_cast<float>(inside / count);
      }
      o[y * w + x] = value;
    }
  }
  return out;
}

}  // namespace

PYBIND11_MODULE(_coverage_kernel, m) {
  m.doc() = "Area coverage of a box's pixels by a filled ellipse (reference: detection.detector.needles).";
  m.def("coverage", &coverage, py::arg("cx"), py::arg("cy"), py::arg("a"), py::arg("b"), py::arg("cos_theta"),
        py::arg("sin_theta"), py::arg("x0"), py::arg("y0"), py::arg("w"), py::arg("h"), py::arg("supersampling"),
        py::arg("half_diagonal"));
}
