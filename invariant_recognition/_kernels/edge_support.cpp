// Compiled kernel of invariant_recognition.recognition.verification: the edge
// probes of projected conics' perimeter samples.
//
// The numpy code of verification._edge_offsets is the reference; this file
// does the same per sample: it probes the padded edge-index map at the given
// offsets along the sample's normal (pixels rounded half to even, as np.rint),
// notes whether any probe lands on an edgel, and keeps the smallest distance
// along the normal to an edgel whose gradient is within the angle limit of the
// normal and which lies within the search radius.  The numpy version gathers
// every probe of every sample into arrays first; a frame's verification makes
// tens of thousands of probes of which a few percent land on edgels.
//
// Layouts (C order): points, normals (n, 2) float64 px (points inside the
// image, normals unit or not finite: such a sample probes with a zero normal);
// padded (h + 2 pad, w + 2 pad) int32, the edgel index of each pixel or -1;
// positions, edgel_normals (m, 2) float64; offsets (k,) float64 along the
// normal, px.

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
using Indices = py::array_t<std::int32_t, py::array::c_style | py::array::forcecast>;

void check_rows(const Doubles& a, py::ssize_t columns, const char* what) {
  if (a.ndim() != 2 || a.shape(1) != columns)
    throw std::invalid_argument(std::string(what) + " must be an (n, " + std::to_string(columns) + ") array");
}

// edge_offsets(points, normals, padded, pad, positions, edgel_normals, offsets, radius, min_cosine)
//   -> (distance (n,) px or inf, evidence (n,) bool).
py::tuple edge_offsets(Doubles points, Doubles normals, Indices padded, int pad, Doubles positions,
                       Doubles edgel_normals, Doubles offsets, double radius, double min_cosine) {
  check_rows(points, 2, "points");
  check_rows(normals, 2, "normals");
  check_rows(positions, 2, "positions");
  check_rows(edgel_normals, 2, "edgel_normals");
  if (normals.shape(0) != points.shape(0)) throw std::invalid_argument("normals must have one row per point");
  if (edgel_normals.shape(0) != positions.shape(0))
    throw std::invalid_argument("edgel_normals must have one row per edgel position");
  if (padded.ndim() != 2) throw std::invalid_argument("padded must be a 2-D index map");
  if (offsets.ndim() != 1) throw std::invalid_argument("offsets must be a 1-D array of px along the normal");
  if (pad < 0) throw std::invalid_argument("pad must be >= 0 px");
  const py::ssize_t n = points.shape(0), m = positions.shape(0), probes = offsets.shape(0);
  const py::ssize_t rows = padded.shape(0), cols = padded.shape(1);
  const double* P = points.data();
  const double* N = normals.data();
  const std::int32_t* map = padded.data();
  const double* E = positions.data();
  const double* G = edgel_normals.data();
  const double* O = offsets.data();
  py::array_t<double> distance(n);
  py::array_t<bool> evidence(n);
  double* out = distance.mutable_data();
  bool* seen = evidence.mutable_data();
  const double inf = std::numeric_limits<double>::infinity();
  for (py::ssize_t i = 0; i < n; ++i) {
    const double x = P[2 * i], y = P[2 * i + 1];
    const bool finite = std::isfinite(N[2 * i]) && std::isfinite(N[2 * i + 1]);
    const double nx = std::isfinite(N[2 * i]) ? N[2 * i] : 0.0, ny = std::isfinite(N[2 * i + 1]) ? N[2 * i + 1] : 0.0;
    double best = inf;
    bool any = false;
    for (py::ssize_t k = 0; k < probes; ++k) {
      const double px = std::nearbyint(x + O[k] * nx), py_ = std::nearbyint(y + O[k] * ny);
      const double row = py_ + pad, col = px + pad;
      if (!(row >= 0 && row < rows && col >= 0 && col < cols)) continue;
      const std::int32_t e = map[static_cast<py::ssize_t>(row) * cols + static_cast<py::ssize_t>(col)];
      if (e < 0) continue;
      if (e >= m) throw std::invalid_argument("padded holds an edgel index beyond the edgel positions");
      any = true;
      const double cosine = std::abs(G[2 * e] * nx + G[2 * e + 1] * ny);
      const double offset = std::abs((E[2 * e] - x) * nx + (E[2 * e + 1] - y) * ny);
      if (cosine >= min_cosine && offset <= radius && offset < best) best = offset;
    }
    out[i] = best;
    seen[i] = any && finite;
  }
  return py::make_tuple(distance, evidence);
}

}  // namespace

PYBIND11_MODULE(_edge_kernel, m) {
  m.doc() = "Compiled edge probes of perimeter samples (invariant_recognition.recognition.verification is the "
            "reference).";
  m.def("edge_offsets", &edge_offsets, py::arg("points"), py::arg("normals"), py::arg("padded"), py::arg("pad"),
        py::arg("positions"), py::arg("edgel_normals"), py::arg("offsets"), py::arg("radius"), py::arg("min_cosine"),
        "Per sample: distance (px, along the normal) to the nearest compatible edgel (inf if none), and whether "
        "any edgel lies on its probes.");
}
