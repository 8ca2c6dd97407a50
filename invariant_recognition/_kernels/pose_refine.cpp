// Compiled kernel of invariant_recognition.pose.backprojection: the sample
// residuals of plane poses and their Levenberg-Marquardt refinement.
//
// The numpy code of backprojection.py is the reference; this file computes the
// same quantities sample by sample (the mapped model samples, their foot points
// on the target ellipses by Newton's method on Eberly's function, the signed
// orthogonal distances, the analytic Jacobian), and runs the whole refinement
// loop (damping, Rodrigues update, the focal length as a seventh parameter, the
// stopping rules) in one call.  A refinement has a hundred or so samples and up
// to twenty steps, each a few dozen small array operations in numpy: there the
// cost per call, not the arithmetic, sets the time.
//
// Layouts (float64, C order): points (n, 2) plane samples in metres; targets
// (n, 6) the parameters (cx, cy, cos theta, sin theta, a, b) of the image
// ellipse (px) each sample should land on; K (3, 3) px; R (3, 3) or (m, 3, 3);
// t (3,) or (m, 3) metres.  Residuals are px; a sample behind the camera, or
// whose distance is not finite, gets 1e6.
//
// The foot-point iteration stops per sample after a step of at most 1e-7 of the
// root (numpy stops when every sample of the array has), so roots agree with
// the reference to about 1e-14 relative; the refinement's linear solves use
// Gaussian elimination with partial pivoting (LAPACK's gesv in numpy).

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <tuple>
#include <vector>

namespace py = pybind11;

namespace {

constexpr int kFootIterations = 40;  // backprojection._FOOT_ITERATIONS
constexpr double kFootStepTol = 1e-7;  // backprojection._FOOT_STEP_TOL
constexpr double kConverged = 1e-9;  // backprojection._CONVERGED
constexpr double kConvergedPx = 1e-5;  // backprojection._CONVERGED_PX
constexpr double kFarPx = 1e6;  // the residual of a sample that cannot be measured
constexpr int kDampingTries = 8;

using Mat3 = std::array<double, 9>;  // row-major
using Vec3 = std::array<double, 3>;

struct Sample {
  double X, Y;  // plane point, metres
  double cx, cy, c, s, a, b;  // target ellipse
};

// What the Jacobian needs of one sample at one pose.
struct AtSample {
  double res;
  double root;
  double arm[3];  // R X, metres
  double u, v;  // mapped sample, px
  double safe;  // depth (1 behind the camera)
  bool front;
  double fx, fy, lx, ly;  // foot point and sample in the axis frame
};

struct Camera {
  Mat3 K;
};

// Foot point of a first-quadrant point (u, v) on the axis-aligned ellipse (a, b); as backprojection._foot_points.
inline void foot_point(double u, double v, double a, double b, const double* start, double& dist, double& x,
                       double& y, double& root) {
  u = std::max(u, 1e-12 * a);
  v = std::max(v, 1e-12 * b);
  const double gap = a * a - b * b, au = a * u, bv = b * v;
  const double lower = std::max(bv, au - gap), upper = std::hypot(au, bv);
  root = start ? std::min(std::max(*start, lower), upper) : lower;
  for (int k = 0; k < kFootIterations; ++k) {
    const double shifted = root + gap;
    double pp = au / shifted, qq = bv / root;
    pp *= pp;
    qq *= qq;
    double step = root + (pp + qq - 1) / (2 * (pp / shifted + qq / root));
    step = std::min(std::max(step, lower), upper);
    const bool done = std::abs(step - root) <= kFootStepTol * root;
    root = step;
    if (done) break;
  }
  x = a * a * u / (root + gap);
  y = b * b * v / root;
  const double d = std::hypot(x - u, y - v);
  const double ru = u / a, rv = v / b;
  dist = (ru * ru + rv * rv < 1) ? -d : d;
}

inline void at_sample(const Sample& p, const Mat3& K, const Mat3& R, const Vec3& t, const double* start,
                      AtSample& out) {
  const double ax = R[0] * p.X + R[1] * p.Y, ay = R[3] * p.X + R[4] * p.Y, az = R[6] * p.X + R[7] * p.Y;
  out.arm[0] = ax;
  out.arm[1] = ay;
  out.arm[2] = az;
  const double cx = ax + t[0], cy = ay + t[1], cz = az + t[2];
  out.front = cz > 0;
  out.safe = out.front ? cz : 1.0;
  out.u = (K[0] * cx + K[1] * cy + K[2] * cz) / out.safe;
  out.v = (K[3] * cx + K[4] * cy + K[5] * cz) / out.safe;
  const double du = out.u - p.cx, dv = out.v - p.cy;
  out.lx = du * p.c + dv * p.s;
  out.ly = dv * p.c - du * p.s;
  double dist;
  foot_point(std::abs(out.lx), std::abs(out.ly), p.a, p.b, start, dist, out.fx, out.fy, out.root);
  out.res = (out.front && std::isfinite(dist)) ? dist : kFarPx;
}

// One Jacobian row (backprojection._jacobian): rotation increment, translation, and with focal log f.
inline void jacobian_row(const Sample& p, const AtSample& s, const Mat3& K, bool focal, double* row) {
  if (!s.front) {
    for (int j = 0; j < (focal ? 7 : 6); ++j) row[j] = 0.0;
    return;
  }
  double nx = std::copysign(s.fx / (p.a * p.a), s.lx), ny = std::copysign(s.fy / (p.b * p.b), s.ly);
  const double norm = std::hypot(nx, ny);
  nx /= norm;
  ny /= norm;
  const double n0 = nx * p.c - ny * p.s, n1 = nx * p.s + ny * p.c;
  double g0 = (n0 * K[0] + n1 * K[3]) / s.safe;
  double g1 = (n0 * K[1] + n1 * K[4]) / s.safe;
  double g2 = (n0 * K[2] + n1 * K[5]) / s.safe;
  g2 -= (n0 * s.u + n1 * s.v) / s.safe;
  const double* a = s.arm;
  row[0] = a[1] * g2 - a[2] * g1;
  row[1] = a[2] * g0 - a[0] * g2;
  row[2] = a[0] * g1 - a[1] * g0;
  row[3] = g0;
  row[4] = g1;
  row[5] = g2;
  if (focal) row[6] = n0 * (s.u - K[2]) + n1 * (s.v - K[5]);
}

// Solves A x = b (n <= 7) by Gaussian elimination with partial pivoting; false when A is singular.
bool solve(int n, double* A, double* b) {
  for (int col = 0; col < n; ++col) {
    int pivot = col;
    for (int r = col + 1; r < n; ++r)
      if (std::abs(A[r * n + col]) > std::abs(A[pivot * n + col])) pivot = r;
    if (A[pivot * n + col] == 0.0 || !std::isfinite(A[pivot * n + col])) return false;
    if (pivot != col) {
      for (int j = 0; j < n; ++j) std::swap(A[col * n + j], A[pivot * n + j]);
      std::swap(b[col], b[pivot]);
    }
    for (int r = col + 1; r < n; ++r) {
      const double f = A[r * n + col] / A[col * n + col];
      if (f == 0.0) continue;
      for (int j = col; j < n; ++j) A[r * n + j] -= f * A[col * n + j];
      b[r] -= f * b[col];
    }
  }
  for (int r = n - 1; r >= 0; --r) {
    double v = b[r];
    for (int j = r + 1; j < n; ++j) v -= A[r * n + j] * b[j];
    b[r] = v / A[r * n + r];
  }
  return true;
}

// exp([w]x) R and t + dt (backprojection._apply, Rodrigues' formula).
void apply_step(const Mat3& R, const Vec3& t, const double* delta, Mat3& R_out, Vec3& t_out) {
  const double angle = std::sqrt(delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2]);
  const double safe = angle > 0 ? angle : 1.0;
  const double x = delta[0] / safe, y = delta[1] / safe, z = delta[2] / safe;
  Mat3 skew = {0.0, -z, y, z, 0.0, -x, -y, x, 0.0};
  Mat3 sq{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double v = 0;
      for (int k = 0; k < 3; ++k) v += skew[i * 3 + k] * skew[k * 3 + j];
      sq[i * 3 + j] = v;
    }
  const double sn = std::sin(angle), cs = 1 - std::cos(angle);
  Mat3 step{};
  for (int i = 0; i < 9; ++i) step[i] = (i % 4 == 0 ? 1.0 : 0.0) + sn * skew[i] + cs * sq[i];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double v = 0;
      for (int k = 0; k < 3; ++k) v += step[i * 3 + k] * R[k * 3 + j];
      R_out[i * 3 + j] = v;
    }
  for (int i = 0; i < 3; ++i) t_out[i] = t[i] + delta[3 + i];
}

// K with fx = fy scaled by exp(log_step) (the step clipped to [-1, 1]), kept within [lo, hi] px.
Mat3 scaled_focal(const Mat3& K, double log_step, double lo, double hi) {
  Mat3 out = K;
  const double f = K[0] * std::exp(std::min(std::max(log_step, -1.0), 1.0));
  out[0] = out[4] = std::min(std::max(f, lo), hi);
  return out;
}

std::vector<Sample> samples_of(const py::array_t<double, py::array::c_style | py::array::forcecast>& points,
                               const py::array_t<double, py::array::c_style | py::array::forcecast>& targets) {
  if (points.ndim() != 2 || points.shape(1) != 2)
    throw std::invalid_argument("points must be an (n, 2) array of plane points, metres");
  if (targets.ndim() != 2 || targets.shape(1) != 6 || targets.shape(0) != points.shape(0))
    throw std::invalid_argument("targets must be an (n, 6) array, one row (cx, cy, cos, sin, a, b) per point");
  const auto P = points.unchecked<2>();
  const auto T = targets.unchecked<2>();
  std::vector<Sample> out(points.shape(0));
  for (py::ssize_t i = 0; i < points.shape(0); ++i)
    out[i] = {P(i, 0), P(i, 1), T(i, 0), T(i, 1), T(i, 2), T(i, 3), T(i, 4), T(i, 5)};
  return out;
}

Mat3 mat3_of(const py::array_t<double, py::array::c_style | py::array::forcecast>& m, const char* name,
             py::ssize_t offset = 0) {
  Mat3 out;
  const double* d = m.data() + offset;
  for (int i = 0; i < 9; ++i) out[i] = d[i];
  for (double v : out)
    if (!std::isfinite(v)) throw std::invalid_argument(std::string(name) + " must be finite");
  return out;
}

// The residuals of one pose; with start (n,) roots of a nearby pose to start the foot points from.
double evaluate(const std::vector<Sample>& samples, const Mat3& K, const Mat3& R, const Vec3& t,
                const double* start, std::vector<AtSample>& at) {
  at.resize(samples.size());
  double cost = 0;
  for (size_t i = 0; i < samples.size(); ++i) {
    at_sample(samples[i], K, R, t, start ? start + i : nullptr, at[i]);
    cost += at[i].res * at[i].res;
  }
  return cost;
}

// residuals(points, targets, K, R (m, 3, 3), t (m, 3), start (m, n) or None) -> (res (m, n), roots (m, n)).
py::tuple residuals(py::array_t<double, py::array::c_style | py::array::forcecast> points,
                    py::array_t<double, py::array::c_style | py::array::forcecast> targets,
                    py::array_t<double, py::array::c_style | py::array::forcecast> K,
                    py::array_t<double, py::array::c_style | py::array::forcecast> R,
                    py::array_t<double, py::array::c_style | py::array::forcecast> t,
                    std::optional<py::array_t<double, py::array::c_style | py::array::forcecast>> start) {
  const auto samples = samples_of(points, targets);
  if (K.ndim() != 2 || K.shape(0) != 3 || K.shape(1) != 3) throw std::invalid_argument("K must be 3x3");
  if (R.ndim() != 3 || R.shape(1) != 3 || R.shape(2) != 3) throw std::invalid_argument("R must be (m, 3, 3)");
  const py::ssize_t m = R.shape(0), n = static_cast<py::ssize_t>(samples.size());
  if (t.ndim() != 2 || t.shape(0) != m || t.shape(1) != 3) throw std::invalid_argument("t must be (m, 3), one per R");
  if (start && (start->ndim() != 2 || start->shape(0) != m || start->shape(1) != n))
    throw std::invalid_argument("start must be (m, n) roots, one row per pose");
  const Mat3 camera = mat3_of(K, "K");
  py::array_t<double> res({m, n}), roots({m, n});
  auto r = res.mutable_unchecked<2>();
  auto q = roots.mutable_unchecked<2>();
  const double* tt = t.data();
  std::vector<AtSample> at;
  for (py::ssize_t k = 0; k < m; ++k) {
    const Mat3 rot = mat3_of(R, "R", k * 9);
    const Vec3 trans = {tt[k * 3], tt[k * 3 + 1], tt[k * 3 + 2]};
    evaluate(samples, camera, rot, trans, start ? start->data() + k * n : nullptr, at);
    for (py::ssize_t i = 0; i < n; ++i) {
      r(k, i) = at[i].res;
      q(k, i) = at[i].root;
    }
  }
  return py::make_tuple(res, roots);
}

// refine(points, targets, K, R, t, iterations, focal_range or None, start roots (n,) or None)
//   -> (R, t, K, res, roots, converged): backprojection._refine.
py::tuple refine(py::array_t<double, py::array::c_style | py::array::forcecast> points,
                 py::array_t<double, py::array::c_style | py::array::forcecast> targets,
                 py::array_t<double, py::array::c_style | py::array::forcecast> K,
                 py::array_t<double, py::array::c_style | py::array::forcecast> R,
                 py::array_t<double, py::array::c_style | py::array::forcecast> t, int iterations,
                 std::optional<std::pair<double, double>> focal_range,
                 std::optional<py::array_t<double, py::array::c_style | py::array::forcecast>> start) {
  const auto samples = samples_of(points, targets);
  const size_t n = samples.size();
  if (n == 0) throw std::invalid_argument("no samples to refine against");
  if (K.ndim() != 2 || K.shape(0) != 3 || K.shape(1) != 3) throw std::invalid_argument("K must be 3x3");
  if (R.ndim() != 2 || R.shape(0) != 3 || R.shape(1) != 3) throw std::invalid_argument("R must be 3x3");
  if (t.size() != 3) throw std::invalid_argument("t must have 3 entries");
  if (start && (start->ndim() != 1 || static_cast<size_t>(start->shape(0)) != n))
    throw std::invalid_argument("start must be (n,) roots, one per sample");
  const bool focal = focal_range.has_value();
  const double lo = focal ? focal_range->first : 0.0, hi = focal ? focal_range->second : 0.0;
  const int dim = focal ? 7 : 6;
  Mat3 camera = mat3_of(K, "K"), rot = mat3_of(R, "R");
  Vec3 trans = {t.data()[0], t.data()[1], t.data()[2]};
  std::vector<AtSample> at, cand;
  double cost = evaluate(samples, camera, rot, trans, start ? start->data() : nullptr, at);
  double damping = 1e-3;
  bool converged = false;
  std::vector<double> roots(n);
  double delta[7] = {0, 0, 0, 0, 0, 0, 0};
  for (int it = 0; it < iterations && !converged; ++it) {
    double normal[49] = {}, grad[7] = {}, row[7];
    for (size_t i = 0; i < n; ++i) {
      jacobian_row(samples[i], at[i], camera, focal, row);
      for (int a = 0; a < dim; ++a) {
        grad[a] += row[a] * at[i].res;
        for (int b = a; b < dim; ++b) normal[a * dim + b] += row[a] * row[b];
      }
    }
    for (int a = 0; a < dim; ++a)
      for (int b = 0; b < a; ++b) normal[a * dim + b] = normal[b * dim + a];
    bool improved = false;
    for (size_t i = 0; i < n; ++i) roots[i] = at[i].root;
    for (int attempt = 0; attempt < kDampingTries; ++attempt) {
      double lhs[49], rhs[7];
      for (int a = 0; a < dim * dim; ++a) lhs[a] = normal[a];
      for (int a = 0; a < dim; ++a) {
        lhs[a * dim + a] += damping * (normal[a * dim + a] + 1e-30);
        rhs[a] = grad[a];
      }
      if (!solve(dim, lhs, rhs)) break;
      for (int a = 0; a < dim; ++a) delta[a] = -rhs[a];
      Mat3 cand_r;
      Vec3 cand_t;
      apply_step(rot, trans, delta, cand_r, cand_t);
      const Mat3 cand_k = focal ? scaled_focal(camera, delta[6], lo, hi) : camera;
      const double cand_cost = evaluate(samples, cand_k, cand_r, cand_t, roots.data(), cand);
      if (cand_cost < cost) {
        const double gain_px = (std::sqrt(cost) - std::sqrt(cand_cost)) / std::sqrt(static_cast<double>(n));
        const bool small = cost - cand_cost < kConverged * cost || gain_px < kConvergedPx;
        rot = cand_r;
        trans = cand_t;
        camera = cand_k;
        std::swap(at, cand);
        cost = cand_cost;
        damping = std::max(damping / 10, 1e-12);
        improved = !small;
        break;
      }
      damping *= 10;
    }
    if (!improved || std::max({std::abs(delta[0]), std::abs(delta[1]), std::abs(delta[2])}) < 1e-13)
      converged = true;
  }
  py::array_t<double> R_out({3, 3}), t_out(3), K_out({3, 3}), res(n), root_out(n);
  std::copy(rot.begin(), rot.end(), R_out.mutable_data());
  std::copy(trans.begin(), trans.end(), t_out.mutable_data());
  std::copy(camera.begin(), camera.end(), K_out.mutable_data());
  double* r = res.mutable_data();
  double* q = root_out.mutable_data();
  for (size_t i = 0; i < n; ++i) {
    r[i] = at[i].res;
    q[i] = at[i].root;
  }
  return py::make_tuple(R_out, t_out, K_out, res, root_out, converged);
}

}  // namespace

PYBIND11_MODULE(_pose_kernel, m) {
  m.doc() = "Compiled sample residuals and Levenberg-Marquardt refinement of plane poses "
            "(invariant_recognition.pose.backprojection is the reference).";
  m.def("residuals", &residuals, py::arg("points"), py::arg("targets"), py::arg("K"), py::arg("R"), py::arg("t"),
        py::arg("start") = py::none(),
        "Signed orthogonal distances (px) of the samples mapped by each pose, and the foot points' roots.");
  m.def("refine", &refine, py::arg("points"), py::arg("targets"), py::arg("K"), py::arg("R"), py::arg("t"),
        py::arg("iterations"), py::arg("focal_range") = py::none(), py::arg("start") = py::none(),
        "Levenberg-Marquardt of the pose (and with focal_range the focal length): (R, t, K, res, roots, converged).");
}
