// Compiled kernel of invariant_recognition.recognition.projective: the
// homographies of conditioned conic-pair correspondences, pair by pair.
//
// The numpy code of projective._solved is the reference; this file does its
// steps for one pair at a time (a frame's pairs are a hundred or so 3x3
// problems, where numpy's cost per call, not the arithmetic, sets the time):
// the image pencil C1^-1 C2 (Gaussian elimination with partial pivoting), its
// eigenvalues (the characteristic cubic, its real roots polished by Newton's
// method) and eigenvectors (the null vector of P - lambda I as the largest
// cross product of two of its rows, a complex pair's second the conjugate of
// the first, refined by two steps of inverse iteration), the image eigenvalues
// sorted and ordered as the model's, for a model with a
// repeated eigenvalue the plane of those two columns given the basis
// conjugate for the first conic, the diagonals, the eight sign choices, the
// real homographies, their duplicates dropped, the residuals and the order.
//
// Eigenvectors come out at another scale than LAPACK's; the homographies do
// not depend on it (a column scaled by s has its root scaled by 1/s), only
// the order in which the eight sign choices enumerate them does, which
// decides nothing but the order of solutions whose residuals tie to
// rounding.  The plane of a repeated eigenvalue is taken as the orthogonal
// complement of the left eigenvector of the third (isolated) eigenvalue,
// which the two eigenvectors of the numpy path span to rounding.
//
// Where this cannot follow the reference to rounding, the pair is handed
// back (``fallback``) for the numpy path: image eigenvalues closer than
// kFallbackGap relative to each other while the model's are apart (the
// eigenvectors are then as ill-conditioned in LAPACK as here), a repeated
// model eigenvalue whose isolated image partner is not real, a basis
// conjugate for the first conic that is not unique to kFallbackGap (the
// first conic nearly a circle in the plane), or anything not finite.
//
// Layouts (float64, C order): models (n, 65) one packed model side per pair
// (projective._ModelSide.packed: lam_m re/im 6, vm_inv re/im 18, a[0] re/im
// 6, a[1] re/im 6, t_model_inv 9, m1 9, m2 9, the two columns of a repeated
// eigenvalue or -1, -1); t_image (n, 3, 3); c1, c2 (n, 3, 3) the conditioned
// image conics at det 1.  Returns (counts (n,) int64 solutions per pair,
// homographies (m, 3, 3), residuals (m,), fallback (n,) bool), the solutions
// pair after pair, each pair's best residual first.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <complex>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <tuple>
#include <vector>

namespace py = pybind11;

namespace {

using Doubles = py::array_t<double, py::array::c_style | py::array::forcecast>;
using cplx = std::complex<double>;
using Real3 = std::array<double, 3>;
using Cplx3 = std::array<cplx, 3>;
using Mat = std::array<double, 9>;    // row-major 3x3
using CMat = std::array<cplx, 9>;     // row-major 3x3

constexpr int kPacked = 65;
constexpr double kRealTolerance = 1e-6;   // projective._REAL_TOLERANCE
constexpr double kFallbackGap = 1e-5;
constexpr double kPermutationTie = 1e-9;  // projective._PERMUTATION_TIE
constexpr double kTiny = 1e-300;
// The orderings of three eigenvalues, in itertools.permutations order.
constexpr int kPermutations[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
// Signs (1, s1, s2) of the square roots, in the order of the four solutions.
constexpr double kSigns[4][3] = {{1, 1, 1}, {1, 1, -1}, {1, -1, 1}, {1, -1, -1}};

// Returns false when the matrix is singular (a zero pivot).
bool solve3(const Mat& a_in, const Mat& b_in, Mat& x) {
  Mat a = a_in, b = b_in;
  for (int col = 0; col < 3; ++col) {
    int pivot = col;
    for (int r = col + 1; r < 3; ++r)
      if (std::abs(a[r * 3 + col]) > std::abs(a[pivot * 3 + col])) pivot = r;
    if (a[pivot * 3 + col] == 0.0) return false;
    if (pivot != col)
      for (int c = 0; c < 3; ++c) {
        std::swap(a[col * 3 + c], a[pivot * 3 + c]);
        std::swap(b[col * 3 + c], b[pivot * 3 + c]);
      }
    for (int r = col + 1; r < 3; ++r) {
      const double f = a[r * 3 + col] / a[col * 3 + col];
      for (int c = col; c < 3; ++c) a[r * 3 + c] -= f * a[col * 3 + c];
      for (int c = 0; c < 3; ++c) b[r * 3 + c] -= f * b[col * 3 + c];
    }
  }
  for (int c = 0; c < 3; ++c)
    for (int r = 2; r >= 0; --r) {
      double s = b[r * 3 + c];
      for (int k = r + 1; k < 3; ++k) s -= a[r * 3 + k] * x[k * 3 + c];
      x[r * 3 + c] = s / a[r * 3 + r];
    }
  return true;
}

bool inverse3(const Mat& a, Mat& out) {
  const Mat eye = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  return solve3(a, eye, out);
}

double det3(const Mat& m) {
  return m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) + m[2] * (m[3] * m[7] - m[4] * m[6]);
}

Mat matmul(const Mat& a, const Mat& b) {
  Mat out{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double s = 0.0;
      for (int k = 0; k < 3; ++k) s += a[i * 3 + k] * b[k * 3 + j];
      out[i * 3 + j] = s;
    }
  return out;
}

double frobenius(const Mat& m) {
  double s = 0.0;
  for (double v : m) s += v * v;
  return std::sqrt(s);
}

// Eigenvalues of the real 3x3 matrix p: three reals, or one real (first) and a
// complex pair (second with positive imaginary part, third its conjugate).
// False when a root is not finite.
bool eigenvalues(const Mat& p, Cplx3& lam, bool& complex_pair) {
  // lambda^3 + a lambda^2 + b lambda + c
  const double a = -(p[0] + p[4] + p[8]);
  const double b = p[0] * p[4] - p[1] * p[3] + p[0] * p[8] - p[2] * p[6] + p[4] * p[8] - p[5] * p[7];
  const double c = -det3(p);
  auto poly = [&](double x) { return ((x + a) * x + b) * x + c; };
  auto slope = [&](double x) { return (3.0 * x + 2.0 * a) * x + b; };
  auto polish = [&](double x) {
    for (int it = 0; it < 3; ++it) {
      const double d = slope(x);
      if (d == 0.0) break;
      const double step = poly(x) / d;
      const double next = x - step;
      if (!std::isfinite(next) || std::abs(poly(next)) >= std::abs(poly(x))) break;
      x = next;
    }
    return x;
  };
  const double shift = a / 3.0;
  const double pp = b - a * a / 3.0;
  const double qq = 2.0 * a * a * a / 27.0 - a * b / 3.0 + c;
  const double disc = qq * qq / 4.0 + pp * pp * pp / 27.0;
  if (disc < 0.0) {  // three real roots
    const double r = std::sqrt(-pp / 3.0);
    const double arg = std::clamp(-qq / (2.0 * r * r * r), -1.0, 1.0);
    const double phi = std::acos(arg) / 3.0;
    constexpr double kThird = 2.0943951023931954923;  // 2 pi / 3
    for (int k = 0; k < 3; ++k) lam[k] = polish(2.0 * r * std::cos(phi - kThird * k) - shift);
    complex_pair = false;
  } else {
    const double s = std::sqrt(disc);
    const double real_root = polish(std::cbrt(-qq / 2.0 + s) + std::cbrt(-qq / 2.0 - s) - shift);
    // The quadratic factor lambda^2 + e lambda + f left by the real root.
    const double e = a + real_root;
    const double f = std::abs(real_root) > 1e-8 ? -c / real_root : b + e * real_root;
    const double half = -e / 2.0;
    const double inside = f - half * half;
    if (inside > 0.0) {
      lam[0] = real_root;
      lam[1] = cplx(half, std::sqrt(inside));
      lam[2] = std::conj(lam[1]);
      complex_pair = true;
    } else {  // disc at rounding from zero: the pair is real after all
      const double w = std::sqrt(-inside);
      lam[0] = real_root;
      lam[1] = polish(half + w);
      lam[2] = polish(half - w);
      complex_pair = false;
    }
  }
  for (const auto& v : lam)
    if (!std::isfinite(v.real()) || !std::isfinite(v.imag())) return false;
  return true;
}

template <typename T>
std::array<T, 3> cross(const std::array<T, 3>& u, const std::array<T, 3>& v) {
  return {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
}

double norm3(const Cplx3& v) { return std::sqrt(std::norm(v[0]) + std::norm(v[1]) + std::norm(v[2])); }

// The unit null vector of m (3x3 complex, near rank 2): the largest cross product of two of its rows
// (``transpose``: of its columns, the left null vector).
Cplx3 null_vector(const CMat& m, bool transpose) {
  auto line = [&](int k) {
    return transpose ? Cplx3{m[k], m[3 + k], m[6 + k]} : Cplx3{m[3 * k], m[3 * k + 1], m[3 * k + 2]};
  };
  Cplx3 best{};
  double best_norm = -1.0;
  for (const auto& [i, j] : {std::pair{0, 1}, std::pair{0, 2}, std::pair{1, 2}}) {
    const Cplx3 v = cross(line(i), line(j));
    const double n = norm3(v);
    if (n > best_norm) {
      best_norm = n;
      best = v;
    }
  }
  if (best_norm > 0.0)
    for (auto& x : best) x /= best_norm;
  return best;
}

// One step of inverse iteration: the solution w of m w = x (m = P - lambda I, nearly singular), at unit norm.
// Gaussian elimination with partial pivoting; a zero pivot is replaced by a tiny one.  The cross product's
// vector is only as good as lambda, found from the characteristic cubic; the step brings it to what the
// matrix itself gives (the eigenvector of an eigenvalue close to another to rounding over their gap).
Cplx3 inverse_step(CMat m, Cplx3 x) {
  double scale = 0.0;
  for (const auto& v : m) scale = std::max(scale, std::abs(v));
  const double floor = std::max(scale, kTiny) * std::numeric_limits<double>::epsilon();
  for (int col = 0; col < 3; ++col) {
    int pivot = col;
    for (int r = col + 1; r < 3; ++r)
      if (std::abs(m[r * 3 + col]) > std::abs(m[pivot * 3 + col])) pivot = r;
    if (pivot != col) {
      for (int c = 0; c < 3; ++c) std::swap(m[col * 3 + c], m[pivot * 3 + c]);
      std::swap(x[col], x[pivot]);
    }
    if (std::abs(m[col * 4]) < floor) m[col * 4] = floor;
    for (int r = col + 1; r < 3; ++r) {
      const cplx f = m[r * 3 + col] / m[col * 4];
      for (int c = col; c < 3; ++c) m[r * 3 + c] -= f * m[col * 3 + c];
      x[r] -= f * x[col];
    }
  }
  Cplx3 w;
  for (int r = 2; r >= 0; --r) {
    cplx v = x[r];
    for (int k = r + 1; k < 3; ++k) v -= m[r * 3 + k] * w[k];
    w[r] = v / m[r * 4];
  }
  const double n = norm3(w);
  if (!(n > 0.0) || !std::isfinite(n)) return x;
  for (auto& v : w) v /= n;
  return w;
}

CMat shifted(const Mat& p, cplx lam) {
  CMat m{};
  for (int i = 0; i < 9; ++i) m[i] = p[i];
  for (int i = 0; i < 3; ++i) m[i * 4] -= lam;
  return m;
}

double min_gap(const Cplx3& lam) {
  const double scale = std::max({std::abs(lam[0]), std::abs(lam[1]), std::abs(lam[2]), kTiny});
  return std::min({std::abs(lam[0] - lam[1]), std::abs(lam[0] - lam[2]), std::abs(lam[1] - lam[2])}) / scale;
}

struct Solution {
  Mat h;
  double residual;
  int column;
};

// conic_mismatch of inv^T m inv against image, as projective._mismatches.
double mismatch(const Mat& inv, const Mat& m, const Mat& image) {
  Mat inv_t{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) inv_t[i * 3 + j] = inv[j * 3 + i];
  Mat mapped = matmul(matmul(inv_t, m), inv);
  const double mn = frobenius(mapped), tn = frobenius(image);
  double minus = 0.0, plus = 0.0;
  for (int i = 0; i < 9; ++i) {
    const double u = mapped[i] / mn, v = image[i] / tn;
    minus += (u - v) * (u - v);
    plus += (u + v) * (u + v);
  }
  return std::min(std::sqrt(minus), std::sqrt(plus));
}

// The solutions of one pair, best residual first; false to hand the pair back to the numpy path.
bool solve_pair(const double* model, const Mat& t_image, const Mat& c1, const Mat& c2, std::vector<Solution>& out) {
  Cplx3 lam_m;
  CMat vm_inv;
  std::array<Cplx3, 2> a;
  Mat t_model_inv, m1, m2;
  for (int k = 0; k < 3; ++k) lam_m[k] = cplx(model[k], model[3 + k]);
  for (int k = 0; k < 9; ++k) vm_inv[k] = cplx(model[6 + k], model[15 + k]);
  for (int c = 0; c < 2; ++c)
    for (int k = 0; k < 3; ++k) a[c][k] = cplx(model[24 + 6 * c + k], model[27 + 6 * c + k]);
  for (int k = 0; k < 9; ++k) {
    t_model_inv[k] = model[36 + k];
    m1[k] = model[45 + k];
    m2[k] = model[54 + k];
  }
  const int di = static_cast<int>(model[63]), dj = static_cast<int>(model[64]);
  const bool double_root = di >= 0;

  Mat p;
  if (!solve3(c1, c2, p)) return false;
  for (double v : p)
    if (!std::isfinite(v)) return false;
  Cplx3 lam;
  bool complex_pair = false;
  if (!eigenvalues(p, lam, complex_pair)) return false;
  if (!double_root && min_gap(lam) < kFallbackGap) return false;

  // The image eigenvalues in the order closest to the model's: of the permutations of the eigenvalues sorted
  // by real then imaginary part, the first whose cost is the least to kPermutationTie.
  std::sort(lam.begin(), lam.end(), [](const cplx& x, const cplx& y) {
    return x.real() < y.real() || (x.real() == y.real() && x.imag() < y.imag());
  });
  std::array<double, 6> costs;
  double least = std::numeric_limits<double>::infinity();
  for (int q = 0; q < 6; ++q) {
    double cost = 0.0;
    for (int k = 0; k < 3; ++k) cost += std::abs(lam_m[k] - lam[kPermutations[q][k]]);
    costs[q] = cost;
    least = std::min(least, cost);
  }
  if (!std::isfinite(least)) return false;
  double magnitude = 0.0;
  for (int k = 0; k < 3; ++k) magnitude += std::abs(lam_m[k]) + std::abs(lam[k]);
  int best = 0;
  while (!(costs[best] <= least + kPermutationTie * magnitude)) ++best;
  Cplx3 ordered;
  for (int k = 0; k < 3; ++k) ordered[k] = lam[kPermutations[best][k]];

  CMat v{};  // eigenvectors as columns, v[row * 3 + column]
  auto set_column = [&](int col, const Cplx3& x) {
    for (int r = 0; r < 3; ++r) v[r * 3 + col] = x[r];
  };
  if (double_root) {
    const int k = 3 - di - dj;
    if (ordered[k].imag() != 0.0) return false;
    const double iso = ordered[k].real();
    Cplx3 right = null_vector(shifted(p, iso), false);
    Cplx3 left = null_vector(shifted(p, iso), true);
    Real3 w = {left[0].real(), left[1].real(), left[2].real()};
    for (auto& x : right) x = x.real();
    set_column(k, right);
    // An orthonormal basis of the plane orthogonal to w, then the rotation diagonalising c1 on it.
    int axis = 0;
    for (int i = 1; i < 3; ++i)
      if (std::abs(w[i]) < std::abs(w[axis])) axis = i;
    Real3 e{0.0, 0.0, 0.0};
    e[axis] = 1.0;
    Real3 u1 = cross(w, e);
    double n1 = std::sqrt(u1[0] * u1[0] + u1[1] * u1[1] + u1[2] * u1[2]);
    if (!(n1 > 0.0)) return false;
    for (auto& x : u1) x /= n1;
    Real3 u2 = cross(w, u1);
    double n2 = std::sqrt(u2[0] * u2[0] + u2[1] * u2[1] + u2[2] * u2[2]);
    if (!(n2 > 0.0)) return false;
    for (auto& x : u2) x /= n2;
    auto form = [&](const Real3& x, const Real3& y) {
      double s = 0.0;
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) s += x[i] * (c1[i * 3 + j] + c1[j * 3 + i]) / 2.0 * y[j];
      return s;
    };
    const double s11 = form(u1, u1), s12 = form(u1, u2), s22 = form(u2, u2);
    const double mean = (s11 + s22) / 2.0, radius = std::hypot((s11 - s22) / 2.0, s12);
    if (!(radius > kFallbackGap * std::max(std::abs(mean) + radius, kTiny))) return false;
    const double theta = 0.5 * std::atan2(2.0 * s12, s11 - s22);  // rotation to the larger eigenvalue's vector
    const double co = std::cos(theta), si = std::sin(theta);
    Real3 larger, smaller;
    for (int i = 0; i < 3; ++i) {
      larger[i] = co * u1[i] + si * u2[i];
      smaller[i] = -si * u1[i] + co * u2[i];
    }
    // numpy's eigh orders ascending: the smaller eigenvalue's vector is the first of the two columns.
    set_column(di, Cplx3{smaller[0], smaller[1], smaller[2]});
    set_column(dj, Cplx3{larger[0], larger[1], larger[2]});
  } else {
    for (int k = 0; k < 3; ++k) {
      const cplx value = ordered[k];
      const CMat m = shifted(p, value);
      Cplx3 x = inverse_step(m, inverse_step(m, null_vector(m, false)));
      if (value.imag() == 0.0)
        for (auto& c : x) c = c.real();
      set_column(k, x);
    }
    // A complex pair's eigenvectors are conjugate.
    for (int k = 0; k < 3; ++k)
      for (int l = k + 1; l < 3; ++l)
        if (ordered[k].imag() != 0.0 && ordered[l] == std::conj(ordered[k]))
          for (int r = 0; r < 3; ++r) v[r * 3 + l] = std::conj(v[r * 3 + k]);
  }
  for (const auto& x : v)
    if (!std::isfinite(x.real()) || !std::isfinite(x.imag())) return false;

  // b_k = diag(V^T C V) for both conics; D^2 ~ a / b.
  std::array<Cplx3, 2> ratio;
  bool solvable = true;
  for (int c = 0; c < 2; ++c) {
    const Mat& conic = c == 0 ? c1 : c2;
    for (int k = 0; k < 3; ++k) {
      cplx s = 0.0;
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) s += v[i * 3 + k] * conic[i * 3 + j] * v[j * 3 + k];
      if (std::abs(s) < kTiny) solvable = false;
      ratio[c][k] = a[c][k] / s;
    }
  }
  if (!solvable) return true;  // no solution, as the reference
  Cplx3 product;
  bool mean = true;
  for (int k = 0; k < 3; ++k) {
    product[k] = ratio[0][k] * ratio[1][k];
    mean = mean && product[k].imag() == 0.0 && product[k].real() > 0.0;
  }
  Cplx3 squares;
  for (int k = 0; k < 3; ++k) {
    if (mean) {
      const double re = ratio[0][k].real();
      const double sign = re > 0.0 ? 1.0 : (re < 0.0 ? -1.0 : 0.0);
      squares[k] = sign * std::sqrt(product[k].real());
    } else {
      squares[k] = ratio[0][k];
    }
  }
  std::vector<Solution> kept;
  std::array<Mat, 8> fulls;
  std::array<Mat, 8> reals;
  std::array<bool, 8> usable{};
  for (int scale = 0; scale < 2; ++scale) {
    Cplx3 roots;
    for (int k = 0; k < 3; ++k) roots[k] = std::sqrt(scale == 0 ? squares[k] : cplx(-squares[k].real(), -squares[k].imag()));
    for (int s = 0; s < 4; ++s) {
      const int col = scale * 4 + s;
      CMat h{};
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) {
          cplx sum = 0.0;
          for (int k = 0; k < 3; ++k) sum += v[i * 3 + k] * (roots[k] * kSigns[s][k]) * vm_inv[k * 3 + j];
          h[i * 3 + j] = sum;
        }
      // Divided by the phase of its largest entry, real to kRealTolerance, unit norm, not singular.
      bool ok = true;
      for (const auto& x : h) ok = ok && std::isfinite(x.real()) && std::isfinite(x.imag());
      if (!ok) continue;
      int big = 0;
      for (int i = 1; i < 9; ++i)
        if (std::abs(h[i]) > std::abs(h[big])) big = i;
      const double size = std::abs(h[big]);
      if (!(size > 0.0)) continue;
      const cplx phase = h[big] / size;
      double max_imag = 0.0, max_real = 0.0;
      Mat real{};
      for (int i = 0; i < 9; ++i) {
        const cplx x = h[i] / phase;
        max_imag = std::max(max_imag, std::abs(x.imag()));
        max_real = std::max(max_real, std::abs(x.real()));
        real[i] = x.real();
      }
      if (!(max_imag <= kRealTolerance * max_real)) continue;
      const double n = frobenius(real);
      if (!(n > 0.0)) continue;
      for (auto& x : real) x /= n;
      if (!(std::abs(det3(real)) >= 1e-12)) continue;
      Mat full = matmul(matmul(t_image, real), t_model_inv);
      const double fn = frobenius(full);
      for (auto& x : full) x /= fn;
      if (full[8] < 0.0)
        for (auto& x : full) x = -x;
      reals[col] = real;
      fulls[col] = full;
      usable[col] = true;
    }
  }
  for (int col = 0; col < 8; ++col) {
    if (!usable[col]) continue;
    bool repeat = false;
    for (int j = 0; j < col && !repeat; ++j) {
      if (!usable[j]) continue;
      double minus = 0.0, plus = 0.0;
      for (int i = 0; i < 9; ++i) {
        minus += (fulls[col][i] - fulls[j][i]) * (fulls[col][i] - fulls[j][i]);
        plus += (fulls[col][i] + fulls[j][i]) * (fulls[col][i] + fulls[j][i]);
      }
      repeat = std::min(std::sqrt(minus), std::sqrt(plus)) < 1e-9;
    }
    if (repeat) continue;
    Mat inv;
    if (!inverse3(reals[col], inv)) return false;
    const double residual = std::max(mismatch(inv, m1, c1), mismatch(inv, m2, c2));
    kept.push_back({fulls[col], residual, col});
  }
  std::stable_sort(kept.begin(), kept.end(), [](const Solution& x, const Solution& y) { return x.residual < y.residual; });
  out.insert(out.end(), kept.begin(), kept.end());
  return true;
}

Mat mat_at(const double* data, py::ssize_t n) {
  Mat m;
  for (int i = 0; i < 9; ++i) m[i] = data[n * 9 + i];
  return m;
}

std::tuple<py::array_t<std::int64_t>, py::array_t<double>, py::array_t<double>, py::array_t<bool>> solve_pairs(
    const Doubles& models, const Doubles& t_image, const Doubles& c1, const Doubles& c2) {
  const py::ssize_t n = models.ndim() == 2 ? models.shape(0) : -1;
  if (n < 0 || models.shape(1) != kPacked) throw std::invalid_argument("models must be (n, 65)");
  for (const Doubles* array : {&t_image, &c1, &c2})
    if (array->ndim() != 3 || array->shape(0) != n || array->shape(1) != 3 || array->shape(2) != 3)
      throw std::invalid_argument("t_image, c1 and c2 must be (n, 3, 3)");
  const double* pm = models.data();
  const double* pt = t_image.data();
  const double* p1 = c1.data();
  const double* p2 = c2.data();
  py::array_t<std::int64_t> counts(n);
  py::array_t<bool> fallback(n);
  auto count = counts.mutable_unchecked<1>();
  auto back = fallback.mutable_unchecked<1>();
  std::vector<Solution> all;
  {
    py::gil_scoped_release release;
    for (py::ssize_t k = 0; k < n; ++k) {
      const std::size_t before = all.size();
      const bool done = solve_pair(pm + k * kPacked, mat_at(pt, k), mat_at(p1, k), mat_at(p2, k), all);
      if (!done) all.resize(before);
      back(k) = !done;
      count(k) = static_cast<std::int64_t>(all.size() - before);
    }
  }
  const auto m = static_cast<py::ssize_t>(all.size());
  py::array_t<double> homographies({m, py::ssize_t{3}, py::ssize_t{3}});
  py::array_t<double> residuals(m);
  double* ph = homographies.mutable_data();
  double* pr = residuals.mutable_data();
  for (py::ssize_t k = 0; k < m; ++k) {
    std::copy(all[k].h.begin(), all[k].h.end(), ph + k * 9);
    pr[k] = all[k].residual;
  }
  return {counts, homographies, residuals, fallback};
}

}  // namespace

PYBIND11_MODULE(_homography_kernel, m) {
  m.doc() = "Compiled pair homographies of invariant_recognition.recognition.projective.";
  m.def("solve_pairs", &solve_pairs, py::arg("models"), py::arg("t_image"), py::arg("c1"), py::arg("c2"),
        "Per conditioned conic pair: (counts, homographies, residuals, fallback); see the file's header.");
}
