// Compiled kernel of invariant_recognition.detection.edges: sub-pixel
// positions, unit normals and magnitudes of Canny's edge pixels.
//
// The numpy code of edges._subpixel (with edges._bilinear_magnitude) is the
// reference; this file does its arithmetic edgel by edgel in the same order
// (no fused multiply-adds, see setup.py), so the results are the same
// numbers.  At each edge pixel the gradient gives the normal; the gradient
// magnitude is sampled bilinearly one pixel either side along it; the vertex
// of the parabola through the three samples is the position (offset clipped
// to +-0.5 px).  numpy makes a dozen passes over tens of thousands of edgels
// with a temporary array each; this makes one.
//
// Layouts (C order): pixels (n, 2) int32 (x, y), inside the image; dx, dy
// (h, w) int16 gradients in 1/scale grey levels per px (subpixel), or float32
// ones (subpixel_float: the gradients of a model image, edges.model_subpixel).

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <stdexcept>

namespace py = pybind11;

namespace {

using Ints = py::array_t<std::int32_t, py::array::c_style | py::array::forcecast>;

// Bilinear sample of hypot(dx, dy) at (px, py), clipped into the image as the reference does.
template <typename T>
inline double bilinear_magnitude(const T* X, const T* Y, py::ssize_t h, py::ssize_t w, double px, double py_) {
  const double x = std::min(std::max(px, 0.0), static_cast<double>(w) - 1.000001);
  const double y = std::min(std::max(py_, 0.0), static_cast<double>(h) - 1.000001);
  const py::ssize_t x0 = static_cast<py::ssize_t>(x), y0 = static_cast<py::ssize_t>(y);
  const double fx = x - static_cast<double>(x0), fy = y - static_cast<double>(y0);
  const double gx_fx = 1 - fx, gy_fy = 1 - fy;
  const py::ssize_t base = y0 * w + x0;
  const py::ssize_t offsets[4] = {0, 1, w, w + 1};
  const double weights[4] = {gx_fx * gy_fy, fx * gy_fy, gx_fx * fy, fx * fy};
  double out = 0.0;
  for (int k = 0; k < 4; ++k) {
    double gx = static_cast<double>(X[base + offsets[k]]), gy = static_cast<double>(Y[base + offsets[k]]);
    gx *= gx;
    gy *= gy;
    gx += gy;
    gx = std::sqrt(gx);
    gx *= weights[k];
    out = k == 0 ? gx : out + gx;
  }
  return out;
}

// subpixel(pixels, dx, dy, scale) -> (positions (n, 2) px, normals (n, 2), magnitude (n,) grey levels / px).
template <typename T>
py::tuple subpixel(Ints pixels, py::array_t<T, py::array::c_style> dx, py::array_t<T, py::array::c_style> dy,
                   double scale) {
  if (pixels.ndim() != 2 || pixels.shape(1) != 2) throw std::invalid_argument("pixels must be an (n, 2) array");
  if (dx.ndim() != 2 || dy.ndim() != 2 || dx.shape(0) != dy.shape(0) || dx.shape(1) != dy.shape(1))
    throw std::invalid_argument("dx and dy must be 2-D gradient images of one size");
  if (!(scale > 0)) throw std::invalid_argument("scale must be > 0");
  const py::ssize_t n = pixels.shape(0), h = dx.shape(0), w = dx.shape(1);
  const std::int32_t* P = pixels.data();
  for (py::ssize_t i = 0; i < n; ++i)
    if (P[2 * i] < 0 || P[2 * i] >= w || P[2 * i + 1] < 0 || P[2 * i + 1] >= h)
      throw std::invalid_argument("pixels must lie inside the gradient images");
  const T* X = dx.data();
  const T* Y = dy.data();
  py::array_t<double> positions({n, static_cast<py::ssize_t>(2)}), normals({n, static_cast<py::ssize_t>(2)});
  py::array_t<double> magnitude(n);
  double* pos = positions.mutable_data();
  double* nor = normals.mutable_data();
  double* mag = magnitude.mutable_data();
  for (py::ssize_t i = 0; i < n; ++i) {
    const py::ssize_t lin = static_cast<py::ssize_t>(P[2 * i + 1]) * w + P[2 * i];
    const double gxe = static_cast<double>(X[lin]), gye = static_cast<double>(Y[lin]);
    const double m0 = std::hypot(gxe, gye);
    const double safe = std::max(m0, 1e-12);
    const double nx = gxe / safe, ny = gye / safe;
    const double cx = static_cast<double>(P[2 * i]), cy = static_cast<double>(P[2 * i + 1]);
    const double m_minus = bilinear_magnitude(X, Y, h, w, cx - nx, cy - ny);
    const double m_plus = bilinear_magnitude(X, Y, h, w, cx + nx, cy + ny);
    const double denom = m_minus - 2.0 * m0 + m_plus;
    double offset = denom < 0 ? 0.5 * (m_minus - m_plus) / denom : 0.0;
    offset = std::min(std::max(offset, -0.5), 0.5);
    pos[2 * i] = cx + offset * nx;
    pos[2 * i + 1] = cy + offset * ny;
    nor[2 * i] = nx;
    nor[2 * i + 1] = ny;
    mag[i] = m0 / scale;
  }
  return py::make_tuple(positions, normals, magnitude);
}

}  // namespace

PYBIND11_MODULE(_subpixel_kernel, m) {
  m.doc() = "Compiled sub-pixel edgels (invariant_recognition.detection.edges is the reference).";
  m.def("subpixel", &subpixel<std::int16_t>, py::arg("pixels"), py::arg("dx"), py::arg("dy"), py::arg("scale"),
        "Sub-pixel positions (px), unit normals and gradient magnitudes (grey levels / px) at edge pixels.");
  m.def("subpixel_float", &subpixel<float>, py::arg("pixels"), py::arg("dx"), py::arg("dy"), py::arg("scale"),
        "The same on float32 gradients (a model image's, see edges.model_subpixel).");
}
