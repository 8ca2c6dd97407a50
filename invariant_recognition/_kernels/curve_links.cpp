// Compiled kernel of invariant_recognition.detection.curves: the runs of the
// border follower's points that visit a pixel first, re-joined where their
// end pixels touch.
//
// The numpy/Python code of curves._first_visit_runs and
// curves._join_touching_runs is the reference; this file does the same steps
// in one pass each.  A thin curve's border visits each pixel twice, so a point
// is kept only at the first visit of its pixel; the kept points fall into
// runs (consecutive kept points of one contour).  Two run ends are joined when
// each is 8-adjacent to (or on) the other and to no third run end of another
// run; a run whose own two ends touch and that has more than 2 pixels is a
// closed loop.  Joined runs are walked in the reference's order: run by run,
// each unused run first followed to the free end of its path, then collected
// from there.  The walk is a pointer chase over thousands of runs a frame,
// which Python does one lookup at a time.
//
// It also fills the drop-outs between curve ends (curves._repair_padded is the
// reference: the ends found by their neighbour count, pairs of ends two
// pixels apart by binary search among them) and thins the padded edge map
// (curves._thin_padded is the reference):
// each pass looks every candidate pixel's packed 8-neighbourhood up in the
// given table, the pixels of one checkerboard phase all against the map as
// it stood before that phase, and clears the removable ones.
//
// Layouts (C order): points (n, 2) int32 pixel (x, y) of all contours, one
// after another; lengths (k,) int64 points per contour; the map the contours
// were traced on is height x width pixels.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <cstdint>
#include <stdexcept>
#include <vector>

namespace py = pybind11;

namespace {

using Ints = py::array_t<std::int32_t, py::array::c_style | py::array::forcecast>;
using Longs = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;

// link_runs(points, lengths, width, height) -> (pixels (m, 2) int32, run_lengths (r,) int64, closed (r,) bool).
py::tuple link_runs(Ints points, Longs lengths, std::int64_t width, std::int64_t height) {
  if (points.ndim() != 2 || points.shape(1) != 2) throw std::invalid_argument("points must be an (n, 2) array");
  if (lengths.ndim() != 1) throw std::invalid_argument("lengths must be a 1-D array of points per contour");
  if (width <= 0 || height <= 0) throw std::invalid_argument("width and height must be > 0 px");
  const std::int64_t n = points.shape(0), contours = lengths.shape(0);
  const std::int32_t* P = points.data();
  const std::int64_t* L = lengths.data();
  std::int64_t total = 0;
  for (std::int64_t c = 0; c < contours; ++c) {
    if (L[c] < 0) throw std::invalid_argument("lengths must be >= 0");
    total += L[c];
  }
  if (total != n) throw std::invalid_argument("lengths must add up to the number of points");
  const std::int64_t size = width * height;
  for (std::int64_t i = 0; i < n; ++i) {
    const std::int64_t x = P[2 * i], y = P[2 * i + 1];
    if (x < 0 || x >= width || y < 0 || y >= height) throw std::invalid_argument("points must lie inside the map");
  }

  // First visits: a point is kept when its pixel was not visited before.
  std::vector<std::uint8_t> visited(static_cast<size_t>(size), 0);
  std::vector<std::int64_t> run_start, run_len;  // into the kept points
  std::vector<std::int32_t> kept;                 // indices of kept points, in order
  kept.reserve(static_cast<size_t>(n));
  std::int64_t i = 0;
  for (std::int64_t c = 0; c < contours; ++c) {
    bool in_run = false;
    for (std::int64_t e = i + L[c]; i < e; ++i) {
      const std::int64_t lin = static_cast<std::int64_t>(P[2 * i + 1]) * width + P[2 * i];
      if (visited[lin]) {
        in_run = false;
        continue;
      }
      visited[lin] = 1;
      if (!in_run) {
        run_start.push_back(static_cast<std::int64_t>(kept.size()));
        run_len.push_back(0);
        in_run = true;
      }
      kept.push_back(static_cast<std::int32_t>(i));
      ++run_len.back();
    }
  }
  const std::int64_t runs = static_cast<std::int64_t>(run_start.size());
  const std::int64_t ends = 2 * runs;

  // End 2k: first pixel of run k, 2k + 1: its last.  Ends per pixel, as linked lists.
  std::vector<std::int64_t> end_lin(static_cast<size_t>(ends));
  std::vector<std::int32_t> head(static_cast<size_t>(size), -1), next(static_cast<size_t>(ends), -1);
  for (std::int64_t k = 0; k < runs; ++k) {
    const std::int32_t a = kept[run_start[k]], b = kept[run_start[k] + run_len[k] - 1];
    end_lin[2 * k] = static_cast<std::int64_t>(P[2 * a + 1]) * width + P[2 * a];
    end_lin[2 * k + 1] = static_cast<std::int64_t>(P[2 * b + 1]) * width + P[2 * b];
  }
  for (std::int64_t e = ends - 1; e >= 0; --e) {
    next[e] = head[end_lin[e]];
    head[end_lin[e]] = static_cast<std::int32_t>(e);
  }
  std::vector<std::uint8_t> closed_run(static_cast<size_t>(runs), 0);
  std::vector<std::int64_t> partner(static_cast<size_t>(ends), -1);
  for (std::int64_t e = 0; e < ends; ++e) {
    const std::int64_t x = end_lin[e] % width, y = end_lin[e] / width, run = e / 2;
    std::int64_t degree = 0, other = -1;
    for (std::int64_t dy = -1; dy <= 1; ++dy) {
      const std::int64_t yy = y + dy;
      if (yy < 0 || yy >= height) continue;
      for (std::int64_t dx = -1; dx <= 1; ++dx) {
        const std::int64_t xx = x + dx;
        if (xx < 0 || xx >= width) continue;
        for (std::int32_t f = head[yy * width + xx]; f >= 0; f = next[f]) {
          if (f == e) continue;
          if (f / 2 == run) {
            if (run_len[run] > 2) closed_run[run] = 1;
            continue;
          }
          ++degree;
          other = f;
        }
      }
    }
    if (degree == 1) partner[e] = other;
  }
  for (std::int64_t e = 0; e < ends; ++e)  // joins are mutual only
    if (partner[e] >= 0 && partner[partner[e]] != e) partner[e] = -2;
  for (std::int64_t e = 0; e < ends; ++e)
    if (partner[e] < 0) partner[e] = -1;

  // The walk over joined runs.
  std::vector<std::uint8_t> used(static_cast<size_t>(runs), 0), seen(static_cast<size_t>(runs), 0);
  std::vector<std::int64_t> seen_list;
  std::vector<std::int32_t> out_points;  // indices of points, in output order
  out_points.reserve(kept.size());
  std::vector<std::int64_t> out_len;
  std::vector<std::uint8_t> out_closed;
  auto append = [&](std::int64_t run, bool reversed) {
    const std::int64_t s = run_start[run], m = run_len[run];
    if (!reversed)
      for (std::int64_t j = 0; j < m; ++j) out_points.push_back(kept[s + j]);
    else
      for (std::int64_t j = m - 1; j >= 0; --j) out_points.push_back(kept[s + j]);
  };
  for (std::int64_t r = 0; r < runs; ++r) {
    if (used[r]) continue;
    if (closed_run[r]) {
      used[r] = 1;
      append(r, false);
      out_len.push_back(run_len[r]);
      out_closed.push_back(1);
      continue;
    }
    std::int64_t start_run = r, entry_end = 2 * r;
    seen[r] = 1;
    seen_list.assign(1, r);
    while (partner[entry_end] >= 0) {
      const std::int64_t prev_run = partner[entry_end] / 2;
      if (seen[prev_run] || used[prev_run]) break;
      seen[prev_run] = 1;
      seen_list.push_back(prev_run);
      entry_end = partner[entry_end] ^ 1;
      start_run = prev_run;
    }
    for (std::int64_t s : seen_list) seen[s] = 0;
    const std::size_t before = out_points.size();
    std::int64_t run = start_run, end = entry_end;
    bool loop = false;
    while (true) {
      used[run] = 1;
      append(run, end % 2 != 0);
      const std::int64_t nxt = partner[end ^ 1];
      if (nxt < 0) break;
      if (used[nxt / 2]) {
        loop = nxt / 2 == start_run;
        break;
      }
      run = nxt / 2;
      end = nxt;
    }
    out_len.push_back(static_cast<std::int64_t>(out_points.size() - before));
    out_closed.push_back(loop ? 1 : 0);
  }

  const std::int64_t m = static_cast<std::int64_t>(out_points.size());
  py::array_t<std::int32_t> pixels({static_cast<py::ssize_t>(m), static_cast<py::ssize_t>(2)});
  std::int32_t* X = pixels.mutable_data();
  for (std::int64_t j = 0; j < m; ++j) {
    X[2 * j] = P[2 * out_points[j]];
    X[2 * j + 1] = P[2 * out_points[j] + 1];
  }
  const py::ssize_t r_out = static_cast<py::ssize_t>(out_len.size());
  py::array_t<std::int64_t> lengths_out(r_out);
  py::array_t<bool> closed_out(r_out);
  std::int64_t* LO = lengths_out.mutable_data();
  bool* CO = closed_out.mutable_data();
  for (py::ssize_t j = 0; j < r_out; ++j) {
    LO[j] = out_len[j];
    CO[j] = out_closed[j] != 0;
  }
  return py::make_tuple(pixels, lengths_out, closed_out);
}

// thin(padded, pixels, iterations, ring, removable): padded (h, w) uint8 0/1, changed in place; pixels (n,)
// int64 flat indices of its set pixels, none on the border; ring (8,) int64 flat offsets of the
// 8-neighbours (bit k of a code: neighbour k); removable (256,) bool per code.
void thin(py::array_t<std::uint8_t, py::array::c_style> padded, Longs pixels, int iterations, Longs ring,
          py::array_t<bool, py::array::c_style | py::array::forcecast> removable) {
  if (padded.ndim() != 2) throw std::invalid_argument("padded must be a 2-D map");
  if (pixels.ndim() != 1) throw std::invalid_argument("pixels must be a 1-D array of flat indices");
  if (ring.ndim() != 1 || ring.shape(0) != 8) throw std::invalid_argument("ring must hold 8 offsets");
  if (removable.ndim() != 1 || removable.shape(0) != 256) throw std::invalid_argument("removable must hold 256 codes");
  const std::int64_t width = padded.shape(1), size = padded.shape(0) * width;
  const std::int64_t* R = ring.data();
  const bool* table = removable.data();
  const std::int64_t n = pixels.shape(0);
  const std::int64_t* L = pixels.data();
  for (std::int64_t i = 0; i < n; ++i) {
    const std::int64_t row = L[i] / width, col = L[i] % width;
    if (L[i] < 0 || L[i] >= size || row == 0 || col == 0 || row == padded.shape(0) - 1 || col == width - 1)
      throw std::invalid_argument("pixels must lie inside the map, off its border");
  }
  std::uint8_t* map = padded.mutable_data();
  std::vector<std::int64_t> phase[2];
  for (std::int64_t i = 0; i < n; ++i) {
    const std::int64_t parity = (L[i] - (L[i] / width) * (width - 1)) & 1;  // (row + column) & 1
    phase[parity].push_back(L[i]);
  }
  std::vector<std::uint8_t> remove;
  for (int it = 0; it < iterations; ++it) {
    bool changed = false;
    for (auto& cand : phase) {
      remove.assign(cand.size(), 0);
      bool any = false;
      for (std::size_t c = 0; c < cand.size(); ++c) {
        unsigned code = 0;
        for (int bit = 0; bit < 8; ++bit) code |= static_cast<unsigned>(map[cand[c] + R[bit]] & 1u) << bit;
        if (table[code]) remove[c] = 1, any = true;
      }
      if (!any) continue;
      std::size_t kept = 0;
      for (std::size_t c = 0; c < cand.size(); ++c) {
        if (remove[c])
          map[cand[c]] = 0;
        else
          cand[kept++] = cand[c];
      }
      cand.resize(kept);
      changed = true;
    }
    if (!changed) break;
  }
}

// repair(padded, pixels, ring) -> fill (m,) int64: padded (h, w) uint8 0/1, changed in place; pixels (n,) int64
// flat indices of its set pixels, none on the border; ring (8,) int64 flat offsets of the 8-neighbours.  The
// curve ends (set pixels with one set 8-neighbour) two pixels apart (Chebyshev) have the background pixel
// between them set; returns those pixels in the reference's order (by offset of the pair, then by end in the
// order of pixels; a pixel between two pairs of ends is listed for each).
py::array_t<std::int64_t> repair(py::array_t<std::uint8_t, py::array::c_style> padded, Longs pixels, Longs ring) {
  if (padded.ndim() != 2) throw std::invalid_argument("padded must be a 2-D map");
  if (pixels.ndim() != 1) throw std::invalid_argument("pixels must be a 1-D array of flat indices");
  if (ring.ndim() != 1 || ring.shape(0) != 8) throw std::invalid_argument("ring must hold 8 offsets");
  const std::int64_t width = padded.shape(1), height = padded.shape(0);
  const std::int64_t n = pixels.shape(0);
  const std::int64_t* L = pixels.data();
  const std::int64_t* R = ring.data();
  for (std::int64_t i = 0; i < n; ++i) {
    const std::int64_t row = L[i] / width, col = L[i] % width;
    if (L[i] < 0 || row == 0 || col == 0 || row >= height - 1 || col == width - 1)
      throw std::invalid_argument("pixels must lie inside the map, off its border");
  }
  std::uint8_t* map = padded.mutable_data();
  std::vector<std::int64_t> ends;
  for (std::int64_t i = 0; i < n; ++i) {
    int count = 0;
    for (int k = 0; k < 8; ++k) count += map[L[i] + R[k]];
    if (count == 1) ends.push_back(L[i]);
  }
  std::vector<std::int64_t> fill;
  if (ends.size() >= 2) {
    std::vector<std::int64_t> sorted(ends);
    std::sort(sorted.begin(), sorted.end());
    // (dy, dx) at Chebyshev distance 2, each pair of ends once, and the pixel between (dy / 2, dx / 2 toward 0).
    const int pairs[8][2] = {{0, 2}, {1, -2}, {1, 2}, {2, -2}, {2, -1}, {2, 0}, {2, 1}, {2, 2}};
    for (const auto& p : pairs) {
      const std::int64_t probe = p[0] * width + p[1], between = (p[0] / 2) * width + p[1] / 2;
      for (std::int64_t e : ends) {
        if (!std::binary_search(sorted.begin(), sorted.end(), e + probe)) continue;
        if (map[e + between] == 0) fill.push_back(e + between);
      }
    }
    for (std::int64_t f : fill) map[f] = 1;
  }
  py::array_t<std::int64_t> out(static_cast<py::ssize_t>(fill.size()));
  std::copy(fill.begin(), fill.end(), out.mutable_data());
  return out;
}

}  // namespace

PYBIND11_MODULE(_curve_kernel, m) {
  m.doc() = "Compiled first-visit runs of traced contours and their joins (invariant_recognition.detection.curves "
            "is the reference).";
  m.def("link_runs", &link_runs, py::arg("points"), py::arg("lengths"), py::arg("width"), py::arg("height"),
        "Joined first-visit runs of the contours: (pixels (m, 2) int32 x, y; points per curve (r,) int64; "
        "closed (r,) bool).");
  m.def("thin", &thin, py::arg("padded"), py::arg("pixels"), py::arg("iterations"), py::arg("ring"),
        py::arg("removable"), "Thin the padded 0/1 edge map in place (see curves.thin_edges).");
  m.def("repair", &repair, py::arg("padded"), py::arg("pixels"), py::arg("ring"),
        "Fill the drop-outs between curve ends of the padded 0/1 map in place; the pixels set (see "
        "curves.repair_dropouts).");
}
