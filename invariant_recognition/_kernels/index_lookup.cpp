// Compiled kernel of invariant_recognition.modelbase.index: the hits of many
// query rows at once.
//
// The numpy code of index._batch_columns (with index._probe) is the
// reference; this file does the same per row: it finds the row's cell on each
// level (u = asinh of the larger and the smaller invariant, cell
// floor(u * inv) on both axes, looked up among the level's sorted cell codes),
// computes the squared distance, in tolerances, of the row to every entry of
// those cells in both conic orders with the same IEEE expressions
// (x = (q - I) * w, x * x + y * y; the direct order kept on ties), keeps those
// within the limit, sorts them by distance, then model id, label rank and pair,
// then the order they were found in, and cuts each row's to max_hits.  The
// numpy version gathers every candidate of every row into arrays first; a
// cluttered frame's lookup has thousands of candidates, of which a third are
// hits.
//
// Layouts (C order): grid (slots, 5) float64 (I1, I2, 1/sigma1, 1/sigma2,
// entry); rows (n, 2) float64 queries; per level l (L levels): inv[l], the
// cell box a_min..a_max, b_min..b_max and b_span (levels (L, 5) int64), its
// cells codes[cell_bounds[l]:cell_bounds[l + 1]] ascending with their slot runs
// starts/stops; per entry its tie keys (model id, label rank, pair i, pair j)
// as ties (entries, 4) int64.  Compiled with -ffp-contract=off: a fused
// multiply-add would round differently from numpy.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace py = pybind11;

namespace {

using Doubles = py::array_t<double, py::array::c_style | py::array::forcecast>;
using Ints = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;

void check_rows(const py::array& a, py::ssize_t columns, const char* what) {
  if (a.ndim() != 2 || a.shape(1) != columns)
    throw std::invalid_argument(std::string(what) + " must be an (n, " + std::to_string(columns) + ") array");
}

struct Found {
  double squared;
  std::int64_t model, label, first, second, order, position;
  bool swapped;
};

bool before(const Found& x, const Found& y) {
  if (x.squared != y.squared) return x.squared < y.squared;
  if (x.model != y.model) return x.model < y.model;
  if (x.label != y.label) return x.label < y.label;
  if (x.first != y.first) return x.first < y.first;
  if (x.second != y.second) return x.second < y.second;
  return x.order < y.order;
}

// batch_hits(grid, rows, inv, levels, cell_bounds, codes, starts, stops, ties, limit, max_hits)
//   -> (owner (k,) int64, squared (k,) float64, positions (k,) int64, swapped (k,) bool); max_hits < 0: no cut.
py::tuple batch_hits(Doubles grid, Doubles rows, Doubles inv, Ints levels, Ints cell_bounds, Ints codes, Ints starts,
                     Ints stops, Ints ties, double limit, std::int64_t max_hits) {
  check_rows(grid, 5, "grid");
  check_rows(rows, 2, "rows");
  check_rows(levels, 5, "levels");
  check_rows(ties, 4, "ties");
  const py::ssize_t count = inv.size();
  if (inv.ndim() != 1 || levels.shape(0) != count || cell_bounds.size() != count + 1)
    throw std::invalid_argument("inv, levels and cell_bounds must describe the same levels");
  if (starts.size() != codes.size() || stops.size() != codes.size())
    throw std::invalid_argument("codes, starts and stops must have one entry per cell");
  const double* G = grid.data();
  const double* Q = rows.data();
  const double* V = inv.data();
  const std::int64_t* box = levels.data();
  const std::int64_t* bounds = cell_bounds.data();
  const std::int64_t* C = codes.data();
  const std::int64_t* S = starts.data();
  const std::int64_t* E = stops.data();
  const std::int64_t* T = ties.data();
  const std::int64_t slots = grid.shape(0), entries = ties.shape(0), cells = codes.size();
  if (count && (bounds[0] != 0 || bounds[count] != cells))
    throw std::invalid_argument("cell_bounds must run from 0 to the number of cells");
  std::vector<std::int64_t> owner;
  std::vector<double> squared;
  std::vector<std::int64_t> positions;
  std::vector<bool> swapped;
  std::vector<Found> found;
  const py::ssize_t n = rows.shape(0);
  for (py::ssize_t r = 0; r < n; ++r) {
    const double q1 = Q[2 * r], q2 = Q[2 * r + 1];
    const double u_hi = std::asinh(q1 >= q2 ? q1 : q2), u_lo = std::asinh(q1 >= q2 ? q2 : q1);
    found.clear();
    std::int64_t order = 0;
    for (py::ssize_t l = 0; l < count; ++l) {
      const double a = std::floor(u_hi * V[l]), b = std::floor(u_lo * V[l]);
      const std::int64_t* lv = box + 5 * l;
      if (!(a >= static_cast<double>(lv[0]) && a <= static_cast<double>(lv[1]) && b >= static_cast<double>(lv[2]) &&
            b <= static_cast<double>(lv[3])))
        continue;
      const std::int64_t code = (static_cast<std::int64_t>(a) - lv[0]) * lv[4] + (static_cast<std::int64_t>(b) - lv[2]);
      const std::int64_t* lo = C + bounds[l];
      const std::int64_t* hi = C + bounds[l + 1];
      const std::int64_t* at = std::lower_bound(lo, hi, code);
      if (at == hi || *at != code) continue;
      const std::int64_t cell = at - C;
      if (S[cell] < 0 || E[cell] > slots || S[cell] > E[cell]) throw std::invalid_argument("a cell's slots lie outside the grid");
      for (std::int64_t s = S[cell]; s < E[cell]; ++s, ++order) {
        const double* g = G + 5 * s;
        double x = (q1 - g[0]) * g[2], y = (q2 - g[1]) * g[3];
        const double direct = x * x + y * y;
        x = (q2 - g[0]) * g[2];
        y = (q1 - g[1]) * g[3];
        const double swap = x * x + y * y;
        const double best = swap < direct ? swap : direct;
        if (!(best <= limit)) continue;
        const std::int64_t p = static_cast<std::int64_t>(g[4]);
        if (p < 0 || p >= entries) throw std::invalid_argument("a slot's entry is not in ties");
        const std::int64_t* t = T + 4 * p;
        found.push_back(Found{best, t[0], t[1], t[2], t[3], order, p, swap < direct});
      }
    }
    std::sort(found.begin(), found.end(), before);
    const std::size_t kept = max_hits < 0 ? found.size() : std::min(found.size(), static_cast<std::size_t>(max_hits));
    for (std::size_t k = 0; k < kept; ++k) {
      owner.push_back(r);
      squared.push_back(found[k].squared);
      positions.push_back(found[k].position);
      swapped.push_back(found[k].swapped);
    }
  }
  const auto k = static_cast<py::ssize_t>(owner.size());
  py::array_t<std::int64_t> owner_out(k), positions_out(k);
  py::array_t<double> squared_out(k);
  py::array_t<bool> swapped_out(k);
  std::copy(owner.begin(), owner.end(), owner_out.mutable_data());
  std::copy(squared.begin(), squared.end(), squared_out.mutable_data());
  std::copy(positions.begin(), positions.end(), positions_out.mutable_data());
  bool* flags = swapped_out.mutable_data();
  for (py::ssize_t j = 0; j < k; ++j) flags[j] = swapped[static_cast<std::size_t>(j)];
  return py::make_tuple(owner_out, squared_out, positions_out, swapped_out);
}

}  // namespace

PYBIND11_MODULE(_lookup_kernel, m) {
  m.doc() = "Hits of many query rows of the invariant index at once (see index._batch_columns).";
  m.def("batch_hits", &batch_hits, py::arg("grid"), py::arg("rows"), py::arg("inv"), py::arg("levels"),
        py::arg("cell_bounds"), py::arg("codes"), py::arg("starts"), py::arg("stops"), py::arg("ties"),
        py::arg("limit"), py::arg("max_hits"));
}
