// Compiled kernel of invariant_recognition.recognition.hypotheses: the greedy
// grouping of a frame's conic-pair matches into consistent groups.
//
// The Python code of hypotheses._grouped is the reference; this file does the
// same steps in the same order.  Matches come in order of distance; a match
// joins the first group (in the order the groups were made) of its model that
// holds one of its two correspondences and contradicts neither, else it makes
// a group of its own.  Then joinable groups (same model, sharing a
// correspondence, contradicting none) are merged, always the lowest joinable
// group first with its lowest partner above it; after a merge into g, a lower
// group that accepts g's mapping is the next to merge.  A group maps each
// model conic to one image conic and back, so its mapping has at most as many
// entries as the model has conics: small vectors searched linearly.
//
// Layouts: model, model_first, image_first, model_second, image_second (n,)
// int64, match k maps model conic model_first[k] to image conic
// image_first[k] and model_second[k] to image_second[k] (the two model conics
// differ, as do the two image conics).  Indices must be below 2^20 and model
// ids below 2^23 (they are packed into one 64-bit key).

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <cstdint>
#include <stdexcept>
#include <unordered_map>
#include <utility>
#include <vector>

namespace py = pybind11;

namespace {

using Ints = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;
using Key = std::uint64_t;

constexpr std::int64_t kConicLimit = std::int64_t{1} << 20;
constexpr std::int64_t kModelLimit = std::int64_t{1} << 23;

Key key_of(std::int64_t model, std::int64_t mod, std::int64_t img) {
  return (static_cast<Key>(model) << 40) | (static_cast<Key>(mod) << 20) | static_cast<Key>(img);
}

struct Group {
  std::int64_t model = 0;
  std::vector<std::pair<std::int64_t, std::int64_t>> mapping;  // (model conic, image conic), in insertion order
  std::vector<std::int64_t> members;                           // match indices, in the order added
  bool alive = true;

  const std::pair<std::int64_t, std::int64_t>* by_model(std::int64_t mod) const {
    for (const auto& entry : mapping)
      if (entry.first == mod) return &entry;
    return nullptr;
  }
  const std::pair<std::int64_t, std::int64_t>* by_image(std::int64_t img) const {
    for (const auto& entry : mapping)
      if (entry.second == img) return &entry;
    return nullptr;
  }
  // True when the correspondences share one with this group and contradict none.
  template <typename Range>
  bool accepts(const Range& correspondences) const {
    bool shared = false;
    for (const auto& [mod, img] : correspondences) {
      const auto* held = by_model(mod);
      if (held != nullptr && held->second != img) return false;
      const auto* back = by_image(img);
      if (back != nullptr && back->first != mod) return false;
      shared = shared || (held != nullptr && held->second == img);
    }
    return shared;
  }
  void set(std::int64_t mod, std::int64_t img) {
    for (auto& entry : mapping)
      if (entry.first == mod) {
        entry.second = img;
        return;
      }
    mapping.emplace_back(mod, img);
  }
};

class Grouping {
 public:
  std::vector<Group> groups;

  void note(std::int64_t n, Key key) {
    auto& holders = where_[key];
    auto at = std::lower_bound(holders.begin(), holders.end(), n);
    if (at == holders.end() || *at != n) holders.insert(at, n);
  }
  const std::vector<std::int64_t>* holders(Key key) const {
    auto found = where_.find(key);
    return found == where_.end() ? nullptr : &found->second;
  }
  // Groups holding one of group x's correspondences, ascending.
  std::vector<std::int64_t> sharing(std::int64_t x) const {
    std::vector<std::int64_t> out;
    const Group& g = groups[x];
    for (const auto& [mod, img] : g.mapping)
      if (const auto* list = holders(key_of(g.model, mod, img))) out.insert(out.end(), list->begin(), list->end());
    std::sort(out.begin(), out.end());
    out.erase(std::unique(out.begin(), out.end()), out.end());
    return out;
  }
  bool shares(std::int64_t x) const {
    const Group& g = groups[x];
    for (const auto& [mod, img] : g.mapping) {
      const auto* list = holders(key_of(g.model, mod, img));
      if (list != nullptr && list->size() > 1) return true;
    }
    return false;
  }
  void absorb(std::int64_t x, std::int64_t y, const std::int64_t* mf, const std::int64_t* imf, const std::int64_t* ms,
              const std::int64_t* ims) {
    Group& other = groups[y];
    for (std::int64_t k : other.members) {
      groups[x].set(mf[k], imf[k]);
      groups[x].set(ms[k], ims[k]);
      groups[x].members.push_back(k);
    }
    for (const auto& [mod, img] : other.mapping) {
      auto& list = where_[key_of(other.model, mod, img)];
      list.erase(std::remove(list.begin(), list.end(), y), list.end());
    }
    other.alive = false;
    other.members.clear();
    const Group& g = groups[x];
    for (const auto& [mod, img] : g.mapping) note(x, key_of(g.model, mod, img));
  }

 private:
  std::unordered_map<Key, std::vector<std::int64_t>> where_;
};

void check(const Ints& a, py::ssize_t n, const char* what) {
  if (a.ndim() != 1 || a.shape(0) != n)
    throw std::invalid_argument(std::string(what) + " must be a 1-D array of one entry per match");
}

// group_matches(model, model_first, image_first, model_second, image_second)
//   -> (group (n,) int64: per match the group it ends in, numbered in the order the groups were made;
//       made (g,) int64: per surviving group, in that order, its number; members (n,) int64: the matches of
//       the surviving groups, group after group, each group's in the order they were added; sizes (g,) int64).
py::tuple group_matches(Ints model, Ints model_first, Ints image_first, Ints model_second, Ints image_second) {
  const py::ssize_t n = model.ndim() == 1 ? model.shape(0) : -1;
  if (n < 0) throw std::invalid_argument("model must be a 1-D array of one model id per match");
  check(model_first, n, "model_first");
  check(image_first, n, "image_first");
  check(model_second, n, "model_second");
  check(image_second, n, "image_second");
  const std::int64_t* md = model.data();
  const std::int64_t* mf = model_first.data();
  const std::int64_t* imf = image_first.data();
  const std::int64_t* ms = model_second.data();
  const std::int64_t* ims = image_second.data();
  for (py::ssize_t k = 0; k < n; ++k) {
    if (md[k] < 0 || md[k] >= kModelLimit) throw std::invalid_argument("model ids must be in [0, 2^23)");
    for (std::int64_t v : {mf[k], imf[k], ms[k], ims[k]})
      if (v < 0 || v >= kConicLimit) throw std::invalid_argument("conic indices must be in [0, 2^20)");
  }
  Grouping state;
  auto& groups = state.groups;
  {
    py::gil_scoped_release release;
    std::vector<std::int64_t> candidates;
    for (py::ssize_t k = 0; k < n; ++k) {
      const Key first = key_of(md[k], mf[k], imf[k]), second = key_of(md[k], ms[k], ims[k]);
      candidates.clear();
      if (const auto* one = state.holders(first)) candidates.insert(candidates.end(), one->begin(), one->end());
      if (const auto* two = state.holders(second)) candidates.insert(candidates.end(), two->begin(), two->end());
      std::sort(candidates.begin(), candidates.end());
      candidates.erase(std::unique(candidates.begin(), candidates.end()), candidates.end());
      const std::pair<std::int64_t, std::int64_t> pairs[2] = {{mf[k], imf[k]}, {ms[k], ims[k]}};
      std::int64_t joined = -1;
      for (std::int64_t c : candidates)
        if (groups[c].accepts(pairs)) {
          joined = c;
          break;
        }
      if (joined < 0) {
        joined = static_cast<std::int64_t>(groups.size());
        groups.emplace_back();
        groups.back().model = md[k];
      }
      Group& g = groups[joined];
      g.set(mf[k], imf[k]);
      g.set(ms[k], ims[k]);
      g.members.push_back(k);
      state.note(joined, first);
      state.note(joined, second);
    }
    std::int64_t x = 0;
    while (x < static_cast<std::int64_t>(groups.size())) {
      std::int64_t partner = -1;
      if (groups[x].alive && state.shares(x))
        for (std::int64_t y : state.sharing(x))
          if (y > x && groups[x].accepts(groups[y].mapping)) {
            partner = y;
            break;
          }
      if (partner < 0) {
        ++x;
        continue;
      }
      state.absorb(x, partner, mf, imf, ms, ims);
      for (std::int64_t w : state.sharing(x))
        if (w < x && groups[w].accepts(groups[x].mapping)) {
          x = w;
          break;
        }
    }
  }
  Ints group(n), members(n);
  std::vector<std::int64_t> made, sizes;
  auto* out_group = group.mutable_data();
  auto* out_members = members.mutable_data();
  py::ssize_t at = 0;
  for (std::int64_t g = 0; g < static_cast<std::int64_t>(groups.size()); ++g) {
    if (!groups[g].alive) continue;
    made.push_back(g);
    sizes.push_back(static_cast<std::int64_t>(groups[g].members.size()));
    for (std::int64_t k : groups[g].members) {
      out_group[k] = g;
      out_members[at++] = k;
    }
  }
  return py::make_tuple(group, py::array_t<std::int64_t>(made.size(), made.data()), members,
                        py::array_t<std::int64_t>(sizes.size(), sizes.data()));
}

}  // namespace

PYBIND11_MODULE(_group_kernel, m) {
  m.doc() = "Greedy grouping of conic-pair matches into consistent groups (see hypotheses._grouped).";
  m.def("group_matches", &group_matches, py::arg("model"), py::arg("model_first"), py::arg("image_first"),
        py::arg("model_second"), py::arg("image_second"));
}
