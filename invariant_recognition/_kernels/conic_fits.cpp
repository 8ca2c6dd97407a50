// Compiled kernel of invariant_recognition.detection.fitting: conic fits of many small
// point sets in one call.
//
// The numpy code of detection/fitting/ is the reference; this file computes the same
// quantities set by set (moments of the normalised points, scatter matrix M,
// Taubin's normalisation V0, the eigenvalue ratio, hyper least squares,
// Halir-Flusser, the invariant fit, the covariances, the geometric residuals
// by foot-point iteration, the coverage of thin ellipses), so the numbers
// agree to rounding (the tests state by how much).  What numpy does as many
// small vectorised calls over a frame's sets is one loop here.
//
// Layouts: points (n, 2) float64 px, C order; offsets (k + 1,) int64, set i
// being points[offsets[i]:offsets[i + 1]], at least 5 points each; conic
// matrices (k, 3, 3) float64; moments (k, 28), the per-set means of x^p y^q of
// the normalised points in the order of fitting.moments.MOMENT_POWERS.
//
// Symmetric eigenproblems (6x6 and 3x3) are solved by cyclic Jacobi rotations,
// which give eigenvalues to high relative accuracy; generalised problems
// A v = mu B v with B positive semi-definite by whitening with B's
// eigen-decomposition (B's eigenvalues floored at 1e-13 of their sum, as in
// fitting.methods._gen_eigs), so they stay symmetric.  Where only the eigenvector of
// the largest |eigenvalue| is wanted and a good start is known (hyper least
// squares, started from Taubin's solution), power iteration finds it.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <initializer_list>
#include <string>
#include <vector>

namespace py = pybind11;

namespace {

constexpr int kMoments = 28;
constexpr int kSectors = 12;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kPi = 3.14159265358979323846;

using Mat6 = std::array<double, 36>;  // row-major
using Mat3 = std::array<double, 9>;
using Vec6 = std::array<double, 6>;

// A carrier term: coefficient * x^p * y^q.
struct Term {
  int c, p, q;
};

// xi = (x^2, 2xy, y^2, 2x, 2y, 1) and its Jacobian columns (d/dx, d/dy).
constexpr Term kXi[6] = {{1, 2, 0}, {2, 1, 1}, {1, 0, 2}, {2, 1, 0}, {2, 0, 1}, {1, 0, 0}};
constexpr Term kJ1[6] = {{2, 1, 0}, {2, 0, 1}, {0, 0, 0}, {2, 0, 0}, {0, 0, 0}, {0, 0, 0}};
constexpr Term kJ2[6] = {{0, 0, 0}, {2, 1, 0}, {2, 0, 1}, {0, 0, 0}, {2, 0, 0}, {0, 0, 0}};
// The six monomials of degree <= 2 (1, x, y, x^2, xy, y^2).
constexpr Term kLow[6] = {{1, 0, 0}, {1, 1, 0}, {1, 0, 1}, {1, 2, 0}, {1, 1, 1}, {1, 0, 2}};

// Index of the moment of x^p y^q in MOMENT_POWERS order ((p, q) for p in 0..6, q in 0..6-p).
constexpr int power_index(int p, int q) { return p * 7 - p * (p - 1) / 2 + q; }

int low_index(int p, int q) {
  for (int s = 0; s < 6; ++s)
    if (kLow[s].p == p && kLow[s].q == q) return s;
  throw std::logic_error("no monomial of degree <= 2 with these powers");
}

// A nonzero entry of v0_coef.
struct V0Term {
  int a, c, l;
  double coef;
};

// Tables built once: V0[xi]_ab = sum_s v0_coef[a][b][s] * m_s, and its nonzero entries.
struct Tables {
  double v0_coef[6][6][6] = {};
  std::vector<V0Term> v0_terms;
  Tables() {
    for (const Term* jac : {kJ1, kJ2})
      for (int a = 0; a < 6; ++a)
        for (int b = 0; b < 6; ++b)
          if (jac[a].c * jac[b].c)
            v0_coef[a][b][low_index(jac[a].p + jac[b].p, jac[a].q + jac[b].q)] += jac[a].c * jac[b].c;
    for (int a = 0; a < 6; ++a)
      for (int c = 0; c < 6; ++c)
        for (int l = 0; l < 6; ++l)
          if (v0_coef[a][c][l] != 0) v0_terms.push_back({a, c, l, v0_coef[a][c][l]});
  }
};

const Tables& tables() {
  static const Tables t;
  return t;
}

// ---------------------------------------------------------------------------
// Small dense linear algebra.

// Rounds of a cyclic Jacobi sweep: the pairs (p, q) of one round are disjoint, so their rotations
// are found from the same matrix (the 2x2 block of one pair is not changed by the others') and
// their square roots and divisions overlap.  Six indices: five rounds of three pairs; three: three
// rounds of one.
template <int N>
struct Rounds;
template <>
struct Rounds<6> {
  static constexpr int count = 5, size = 3;
  static constexpr int pairs[5][3][2] = {{{0, 1}, {2, 3}, {4, 5}}, {{0, 2}, {1, 4}, {3, 5}}, {{0, 3}, {1, 5}, {2, 4}},
                                         {{0, 4}, {1, 3}, {2, 5}}, {{0, 5}, {1, 2}, {3, 4}}};
};
template <>
struct Rounds<3> {
  static constexpr int count = 3, size = 1;
  static constexpr int pairs[3][1][2] = {{{0, 1}}, {{0, 2}}, {{1, 2}}};
};

// Eigen-decomposition of the symmetric n x n matrix a (row-major, lower triangle read) by
// cyclic Jacobi rotations: eigenvalues ascending in evals, eigenvectors as the columns of
// evecs (row-major) when evecs is not null.  An off-diagonal entry is rotated away unless it is
// negligible against both its diagonal entries (then it is set to zero), which gives small
// eigenvalues to high relative accuracy.
template <int N>
void eigh(const double* a_in, double* evals, double* evecs) {
  using R = Rounds<N>;
  double a[N * N];
  double v[N * N];
  for (int i = 0; i < N; ++i)
    for (int j = 0; j <= i; ++j) a[i * N + j] = a[j * N + i] = a_in[i * N + j];
  for (int i = 0; i < N * N; ++i) v[i] = 0.0;
  for (int i = 0; i < N; ++i) v[i * N + i] = 1.0;
  for (int sweep = 0; sweep < 60; ++sweep) {
    bool rotated = false;
    for (int r = 0; r < R::count; ++r) {
      double cs[R::size], sn[R::size], tn[R::size];
      bool active[R::size];
      for (int j = 0; j < R::size; ++j) {
        const int p = R::pairs[r][j][0], q = R::pairs[r][j][1];
        const double apq = a[p * N + q], app = a[p * N + p], aqq = a[q * N + q];
        const double g = 100.0 * std::fabs(apq);
        active[j] = apq != 0.0 && !(std::fabs(app) + g == std::fabs(app) && std::fabs(aqq) + g == std::fabs(aqq));
        if (!active[j]) {
          a[p * N + q] = a[q * N + p] = 0.0;
          continue;
        }
        const double theta = (aqq - app) / (2.0 * apq);
        double t;
        if (std::fabs(theta) > 1e150) {
          t = 0.5 / theta;
        } else {
          t = 1.0 / (std::fabs(theta) + std::sqrt(theta * theta + 1.0));
          if (theta < 0) t = -t;
        }
        tn[j] = t;
        cs[j] = 1.0 / std::sqrt(t * t + 1.0);
        sn[j] = t * cs[j];
      }
      for (int j = 0; j < R::size; ++j) {
        if (!active[j]) continue;
        rotated = true;
        const int p = R::pairs[r][j][0], q = R::pairs[r][j][1];
        const double c = cs[j], s = sn[j], t = tn[j], apq = a[p * N + q];
        for (int k = 0; k < N; ++k) {
          if (k == p || k == q) continue;
          const double akp = a[k * N + p], akq = a[k * N + q];
          a[k * N + p] = a[p * N + k] = c * akp - s * akq;
          a[k * N + q] = a[q * N + k] = s * akp + c * akq;
        }
        a[p * N + p] -= t * apq;
        a[q * N + q] += t * apq;
        a[p * N + q] = a[q * N + p] = 0.0;
        if (evecs)
          for (int k = 0; k < N; ++k) {
            const double vkp = v[k * N + p], vkq = v[k * N + q];
            v[k * N + p] = c * vkp - s * vkq;
            v[k * N + q] = s * vkp + c * vkq;
          }
      }
    }
    if (!rotated) break;
  }
  int order[N];
  for (int i = 0; i < N; ++i) order[i] = i;
  std::stable_sort(order, order + N, [&](int x, int y) { return a[x * N + x] < a[y * N + y]; });
  for (int i = 0; i < N; ++i) {
    evals[i] = a[order[i] * N + order[i]];
    if (evecs)
      for (int k = 0; k < N; ++k) evecs[k * N + i] = v[k * N + order[i]];
  }
}

// out = w^T x w (n x n, row-major).
template <int N>
void congruence(const double* w, const double* x, double* out) {
  double xw[N * N];
  for (int i = 0; i < N; ++i)
    for (int j = 0; j < N; ++j) {
      double s = 0.0;
      for (int k = 0; k < N; ++k) s += x[i * N + k] * w[k * N + j];
      xw[i * N + j] = s;
    }
  for (int i = 0; i < N; ++i)
    for (int j = 0; j < N; ++j) {
      double s = 0.0;
      for (int k = 0; k < N; ++k) s += w[k * N + i] * xw[k * N + j];
      out[i * N + j] = s;
    }
}

// Whitener of the symmetric positive semi-definite b from its eigenpairs: w^T b w = I on b's range,
// eigenvalues floored at 1e-13 of the sum of their magnitudes.
template <int N>
void whitener(const double* lam, const double* u, double* w) {
  double total = 0.0;
  for (int i = 0; i < N; ++i) total += std::fabs(lam[i]);
  const double floor = 1e-13 * total + 1e-300;
  for (int j = 0; j < N; ++j) {
    const double inv = 1.0 / std::sqrt(std::max(lam[j], floor));
    for (int i = 0; i < N; ++i) w[i * N + j] = u[i * N + j] * inv;
  }
}

// ---------------------------------------------------------------------------
// Per-set quantities.

// Moments of one set: centre, scale, validity and the 28 means of x^p y^q of the normalised points.
struct Moments {
  double cx = 0, cy = 0, scale = 1;
  bool valid = false;
  double mom[kMoments] = {};
};

Moments set_moments_of(const double* pts, int64_t n) {
  Moments out;
  double sx = 0, sy = 0;
  for (int64_t i = 0; i < n; ++i) {
    sx += pts[2 * i];
    sy += pts[2 * i + 1];
  }
  out.cx = sx / n;
  out.cy = sy / n;
  double ss = 0;
  for (int64_t i = 0; i < n; ++i) {
    const double rx = pts[2 * i] - out.cx, ry = pts[2 * i + 1] - out.cy;
    ss += rx * rx + ry * ry;
  }
  double scale = std::sqrt(ss / n);
  bool valid = scale > 1e-9 * (1.0 + std::max(std::fabs(out.cx), std::fabs(out.cy)));
  if (!valid) scale = 1.0;
  const double inv = 1.0 / scale;
  // Chunk by chunk: the powers of the normalised coordinates as arrays, then each moment's sum
  // over them in two interleaved partial sums (plain loops the compiler vectorises).
  double sums[kMoments] = {};
  constexpr int64_t chunk = 128;
  double xp[7][chunk], yp[7][chunk];
  for (int64_t start = 0; start < n; start += chunk) {
    const int64_t len = std::min(chunk, n - start);
    for (int64_t i = 0; i < len; ++i) {
      xp[1][i] = (pts[2 * (start + i)] - out.cx) * inv;
      yp[1][i] = (pts[2 * (start + i) + 1] - out.cy) * inv;
    }
    for (int k = 2; k < 7; ++k)
      for (int64_t i = 0; i < len; ++i) {
        xp[k][i] = xp[k - 1][i] * xp[1][i];
        yp[k][i] = yp[k - 1][i] * yp[1][i];
      }
    int row = 0;
    for (int p = 0; p < 7; ++p)
      for (int q = 0; q < 7 - p; ++q, ++row) {
        double acc0 = 0, acc1 = 0;
        int64_t i = 0;
        if (p == 0 && q == 0) {
          acc0 = double(len);
          i = len;
        } else if (p == 0) {
          for (; i + 1 < len; i += 2) {
            acc0 += yp[q][i];
            acc1 += yp[q][i + 1];
          }
          if (i < len) acc0 += yp[q][i];
        } else if (q == 0) {
          for (; i + 1 < len; i += 2) {
            acc0 += xp[p][i];
            acc1 += xp[p][i + 1];
          }
          if (i < len) acc0 += xp[p][i];
        } else {
          for (; i + 1 < len; i += 2) {
            acc0 += yp[q][i] * xp[p][i];
            acc1 += yp[q][i + 1] * xp[p][i + 1];
          }
          if (i < len) acc0 += yp[q][i] * xp[p][i];
        }
        sums[row] += acc0 + acc1;
      }
  }
  for (int r = 0; r < kMoments; ++r) out.mom[r] = sums[r] / n;
  // Collinear sets: the normalised points' 2x2 covariance (trace 1) is singular.
  const double sxx = out.mom[power_index(2, 0)], sxy = out.mom[power_index(1, 1)], syy = out.mom[power_index(0, 2)];
  const double lam_min = (sxx + syy) / 2 - std::sqrt(((sxx - syy) / 2) * ((sxx - syy) / 2) + sxy * sxy);
  out.valid = valid && lam_min > 1e-10;
  out.scale = scale;
  return out;
}

double moment(const double* mom, int p, int q) { return mom[power_index(p, q)]; }

// The scatter matrix M = mean(xi xi^T) (identity for an invalid set).
void scatter(const Moments& s, double* m) {
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j)
      m[i * 6 + j] = s.valid ? double(kXi[i].c * kXi[j].c) * moment(s.mom, kXi[i].p + kXi[j].p, kXi[i].q + kXi[j].q)
                             : double(i == j);
}

// Taubin's normalisation V0 = mean(V0[xi]) (identity for an invalid set).
void taubin_normalisation(const Moments& s, double* v0) {
  const Tables& tb = tables();
  for (int a = 0; a < 6; ++a)
    for (int b = 0; b < 6; ++b) {
      double sum = 0;
      for (int k = 0; k < 6; ++k) sum += s.mom[power_index(kLow[k].p, kLow[k].q)] * tb.v0_coef[a][b][k];
      v0[a * 6 + b] = s.valid ? sum : double(a == b);
    }
}

// Everything the fits of one set share: M, its eigenpairs and whitener, the eigenvalue ratio.
struct Scatter {
  Mat6 m, lam_u, w;
  Vec6 lam;
  Vec6 taubin_y;  // whitened eigenvector of W^T V0 W of largest |mu|: Taubin's fit is w taubin_y
  double ratio = 1.0;
};

Scatter scatter_of(const Moments& s) {
  Scatter out;
  scatter(s, out.m.data());
  eigh<6>(out.m.data(), out.lam.data(), out.lam_u.data());
  whitener<6>(out.lam.data(), out.lam_u.data(), out.w.data());
  Mat6 v0, a, y;
  taubin_normalisation(s, v0.data());
  congruence<6>(out.w.data(), v0.data(), a.data());
  Vec6 mu;
  eigh<6>(a.data(), mu.data(), y.data());
  int best = 0;
  for (int i = 1; i < 6; ++i)
    if (std::fabs(mu[i]) > std::fabs(mu[best])) best = i;
  for (int i = 0; i < 6; ++i) out.taubin_y[i] = y[i * 6 + best];
  double first = 0, second = 0;  // the two largest |mu|
  for (double x : mu) {
    const double m = std::fabs(x);
    if (m > first) {
      second = first;
      first = m;
    } else if (m > second) {
      second = m;
    }
  }
  const double ratio = first > 0 ? second / first : 1.0;
  out.ratio = s.valid ? std::min(ratio, 1.0) : 1.0;
  return out;
}

Vec6 times_w(const double* w, const Vec6& y) {
  Vec6 theta;
  for (int i = 0; i < 6; ++i) {
    double s = 0;
    for (int k = 0; k < 6; ++k) s += w[i * 6 + k] * y[k];
    theta[i] = s;
  }
  return theta;
}

// theta = w y for the eigenvector y of largest |eigenvalue| of the symmetric a (6x6, whitened).
// From start (an approximation of it), by power iteration on a^2 while that converges (a clear
// gap between the two largest |eigenvalues|: each step shrinks the error by their squared ratio),
// else by the full eigen-decomposition.
Vec6 largest_whitened(const double* a, const double* w, const Vec6& start) {
  Mat6 b;
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) {
      double v = 0;
      for (int k = 0; k < 6; ++k) v += a[i * 6 + k] * a[k * 6 + j];
      b[i * 6 + j] = v;
    }
  Vec6 y = start;
  for (int it = 0; it < 40; ++it) {
    Vec6 z;
    double norm = 0, dot = 0;
    for (int i = 0; i < 6; ++i) {
      double v = 0;
      for (int k = 0; k < 6; ++k) v += b[i * 6 + k] * y[k];
      z[i] = v;
      norm += v * v;
      dot += v * y[i];
    }
    norm = std::sqrt(norm);
    if (!(norm > 0) || !std::isfinite(norm)) break;
    const double sign = dot < 0 ? -1.0 : 1.0;
    double change = 0;
    for (int i = 0; i < 6; ++i) {
      z[i] *= sign / norm;
      change = std::max(change, std::fabs(z[i] - y[i]));
    }
    y = z;
    if (change <= 1e-15) return times_w(w, y);
  }
  Vec6 mu;
  Mat6 vecs;
  eigh<6>(a, mu.data(), vecs.data());
  int best = 0;
  for (int i = 1; i < 6; ++i)
    if (std::fabs(mu[i]) > std::fabs(mu[best])) best = i;
  for (int i = 0; i < 6; ++i) y[i] = vecs[i * 6 + best];
  return times_w(w, y);
}

// Kanatani's hyper least squares (see fitting.methods._theta_hyper).
Vec6 theta_hyper(const Moments& s, const Scatter& sc, int64_t count) {
  const Tables& tb = tables();
  const double e[6] = {1, 0, 1, 0, 0, 0};
  Mat6 first;
  taubin_normalisation(s, first.data());
  double xbar[6];
  for (int i = 0; i < 6; ++i) xbar[i] = kXi[i].c * moment(s.mom, kXi[i].p, kXi[i].q);
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) first[i * 6 + j] += xbar[i] * e[j] + xbar[j] * e[i];
  // M5: rank-5 pseudo-inverse of M (the smallest eigenvalue dropped).
  Mat6 m5 = {};
  const double floor = 1e-300 + 1e-15 * std::fabs(sc.lam[5]);
  for (int k = 1; k < 6; ++k) {
    const double inv = 1.0 / std::max(sc.lam[k], floor);
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) m5[i * 6 + j] += sc.lam_u[i * 6 + k] * inv * sc.lam_u[j * 6 + k];
  }
  // weighted[s][i][j] = mean(m_s xi_i xi_j).
  double weighted[6][6][6];
  for (int l = 0; l < 6; ++l)
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j)
        weighted[l][i][j] = double(kLow[l].c * kXi[i].c * kXi[j].c) *
                            moment(s.mom, kLow[l].p + kXi[i].p + kXi[j].p, kLow[l].q + kXi[i].q + kXi[j].q);
  // per_s[l] = sum_ij M5_ij weighted[l][i][j].
  double per_s[6];
  for (int l = 0; l < 6; ++l) {
    double acc = 0;
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) acc += weighted[l][i][j] * m5[i * 6 + j];
    per_s[l] = acc;
  }
  // outer[a][b] = sum_{c, l} V0COEF[a][c][l] (M5 weighted[l])[c][b], over the nonzero V0COEF only.
  double outer[6][6] = {};
  for (const V0Term& term : tb.v0_terms) {
    const int l = term.l, c = term.c;
    for (int b = 0; b < 6; ++b) {
      double t = 0;
      for (int i = 0; i < 6; ++i) t += m5[c * 6 + i] * weighted[l][i][b];
      outer[term.a][b] += term.coef * t;
    }
  }
  Mat6 n;
  for (int a = 0; a < 6; ++a)
    for (int b = 0; b < 6; ++b) {
      double quad = 0;
      for (int l = 0; l < 6; ++l) quad += per_s[l] * tb.v0_coef[a][b][l];
      n[a * 6 + b] = first[a * 6 + b] - (quad + outer[a][b] + outer[b][a]) / double(count);
    }
  Mat6 a;
  congruence<6>(sc.w.data(), n.data(), a.data());
  return largest_whitened(a.data(), sc.w.data(), sc.taubin_y);
}

// Taubin's fit: N = V0 (its eigenvector is found with the eigenvalue ratio).
Vec6 theta_taubin(const Scatter& sc) { return times_w(sc.w.data(), sc.taubin_y); }

// Halir-Flusser reduction (see fitting.methods._reduced) and the choice among its three solutions:
// direct = smallest cost / constraint with a positive constraint (an ellipse), else the
// smallest |cost| / |constraint| (the invariant fit).  NaN theta when there is none.
Vec6 theta_reduced(const double* m, bool direct) {
  // theta_1^T C1 theta_1 = A C - B^2.
  static const double c1[9] = {0.0, 0.0, 0.5, 0.0, -1.0, 0.0, 0.5, 0.0, 0.0};
  double s3[9], lam3[3], u3[9];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) s3[i * 3 + j] = m[(3 + i) * 6 + 3 + j];
  eigh<3>(s3, lam3, u3);
  for (double& l : lam3) l = std::max(l, 1e-300);
  double s3_inv[9];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double t = 0;
      for (int k = 0; k < 3; ++k) t += u3[i * 3 + k] / lam3[k] * u3[j * 3 + k];
      s3_inv[i * 3 + j] = t;
    }
  double back[9], reduced[9];  // back = -S3^-1 S2^T; reduced = S1 + S2 back
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double t = 0;
      for (int k = 0; k < 3; ++k) t += s3_inv[i * 3 + k] * m[j * 6 + 3 + k];
      back[i * 3 + j] = -t;
    }
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double t = m[i * 6 + j];
      for (int k = 0; k < 3; ++k) t += m[i * 6 + 3 + k] * back[k * 3 + j];
      reduced[i * 3 + j] = t;
    }
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < i; ++j) reduced[i * 3 + j] = reduced[j * 3 + i] = (reduced[i * 3 + j] + reduced[j * 3 + i]) / 2;
  // reduced v = lambda C1 v (reduced positive semi-definite) by whitening with reduced's eigenpairs.
  double lr[3], ur[3], wr[9], sr[9], nu[3], y[9];
  eigh<3>(reduced, lr, ur);
  whitener<3>(lr, ur, wr);
  congruence<3>(wr, c1, sr);
  eigh<3>(sr, nu, y);
  int best = -1;
  double best_score = kInf;
  double th1[3][3];
  for (int v = 0; v < 3; ++v) {
    for (int i = 0; i < 3; ++i) {
      double t = 0;
      for (int k = 0; k < 3; ++k) t += wr[i * 3 + k] * y[k * 3 + v];
      th1[v][i] = t;
    }
    double constraint = 0, cost = 0;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        constraint += th1[v][i] * c1[i * 3 + j] * th1[v][j];
        cost += th1[v][i] * reduced[i * 3 + j] * th1[v][j];
      }
    double score = kInf;
    if (direct) {
      if (constraint > 0) score = cost / constraint;
    } else if (std::fabs(constraint) > 1e-300) {
      score = std::fabs(cost) / std::fabs(constraint);
    }
    if (score < best_score) {
      best_score = score;
      best = v;
    }
  }
  Vec6 theta;
  if (best < 0 || !std::isfinite(best_score)) {
    theta.fill(kNaN);
    return theta;
  }
  for (int i = 0; i < 3; ++i) theta[i] = th1[best][i];
  for (int i = 0; i < 3; ++i) {
    double t = 0;
    for (int k = 0; k < 3; ++k) t += back[i * 3 + k] * th1[best][k];
    theta[3 + i] = t;
  }
  return theta;
}

// Normalised-frame theta to the unit-Frobenius pixel conic T^T C_n T, quadratic part's trace >= 0.
Mat3 to_pixels(const Vec6& th, const Moments& s) {
  const double cn[9] = {th[0], th[1], th[3], th[1], th[2], th[4], th[3], th[4], th[5]};
  const double inv = 1.0 / s.scale;
  const double t[9] = {inv, 0, -s.cx / s.scale, 0, inv, -s.cy / s.scale, 0, 0, 1};
  double ct[9];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double acc = 0;
      for (int k = 0; k < 3; ++k) acc += cn[i * 3 + k] * t[k * 3 + j];
      ct[i * 3 + j] = acc;
    }
  Mat3 out;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double acc = 0;
      for (int k = 0; k < 3; ++k) acc += t[k * 3 + i] * ct[k * 3 + j];
      out[i * 3 + j] = acc;
    }
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < i; ++j) out[i * 3 + j] = out[j * 3 + i] = (out[i * 3 + j] + out[j * 3 + i]) / 2;
  const double sign = out[0] + out[4] < 0 ? -1.0 : 1.0;
  double norm = 0;
  for (double x : out) norm += x * x;
  norm = std::sqrt(norm);
  for (double& x : out) x = x * (sign / norm);
  return out;
}

bool all_finite(const Mat3& m) {
  for (double x : m)
    if (!std::isfinite(x)) return false;
  return true;
}

// Semi-minor axis (px) of a real ellipse, NaN otherwise (see fitting.exactness.ellipse_minor_axes).
double minor_axis(const Mat3& m) {
  const double a = m[0], b = m[1], c = m[4], d = m[2], e = m[5], f = m[8];
  const double det = a * c - b * b;
  const double cx = (b * e - c * d) / det, cy = (b * d - a * e) / det;
  const double k = f + d * cx + e * cy;
  const double lam_max = (a + c) / 2 + std::sqrt(((a - c) / 2) * ((a - c) / 2) + b * b);
  const double minor = std::sqrt(-k / lam_max);
  return (det > 0 && k * (a + c) < 0 && std::isfinite(minor)) ? minor : kNaN;
}

// sqrt(a b) (px) of a real ellipse (semi-axes a, b), NaN otherwise (see fitting.exactness.ellipse_mean_radii).
double mean_radius(const Mat3& m) {
  const double a = m[0], b = m[1], c = m[4], d = m[2], e = m[5], f = m[8];
  const double det = a * c - b * b;
  const double k = f + d * (b * e - c * d) / det + e * (b * d - a * e) / det;
  const double radius = std::sqrt(std::fabs(k) / std::sqrt(det));
  return (det > 0 && k * (a + c) < 0 && std::isfinite(radius)) ? radius : kNaN;
}

// Signed orthogonal distances of the n points to the conic m (see fitting.residuals.foot_point_distances), into dist.
// Points are taken in chunks, x and y apart, so that every loop below runs over plain arrays
// (the compiler turns them into vector instructions).
constexpr int64_t kChunk = 256;

void distances(const double* m, const double* pts, int64_t n, int iterations, double* dist) {
  const double a = m[0], b = m[1], c = m[4], d = m[2], e = m[5], f = m[8];
  const bool positive_trace = a + c >= 0;
  double px[kChunk], py[kChunk], x[kChunk], y[kChunk], q0[kChunk];
  for (int64_t start = 0; start < n; start += kChunk) {
    const int64_t len = std::min(kChunk, n - start);
    for (int64_t i = 0; i < len; ++i) {
      px[i] = pts[2 * (start + i)];
      py[i] = pts[2 * (start + i) + 1];
    }
    // From x0 itself the step is q / (2 |u|^2), u = A x + l (half the gradient).
    for (int64_t i = 0; i < len; ++i) {
      const double ux = a * px[i] + b * py[i] + d, uy = b * px[i] + c * py[i] + e;
      const double q = (ux + d) * px[i] + (uy + e) * py[i] + f;
      q0[i] = q;
      const double step = q / std::max(2 * (ux * ux + uy * uy), 1e-250);
      x[i] = px[i] - ux * step;
      y[i] = py[i] - uy * step;
    }
    // Then from the foot point estimate (x, y): step = (q + 2 u.(x0 - x)) / (2 |u|^2).
    for (int it = 1; it < iterations; ++it)
      for (int64_t i = 0; i < len; ++i) {
        const double ux = a * x[i] + b * y[i] + d, uy = b * x[i] + c * y[i] + e;
        double step = (ux + d) * x[i] + (uy + e) * y[i] + f;
        step += ((px[i] - x[i]) * ux + (py[i] - y[i]) * uy) * 2;
        step /= std::max(2 * (ux * ux + uy * uy), 1e-250);
        x[i] = px[i] - ux * step;
        y[i] = py[i] - uy * step;
      }
    // Positive outside: x^T C x there has the sign of the quadratic part's trace.
    for (int64_t i = 0; i < len; ++i) {
      const double dx = x[i] - px[i], dy = y[i] - py[i];
      const double dd = std::sqrt(dx * dx + dy * dy);
      dist[start + i] = ((q0[i] >= 0) != positive_trace) ? -dd : dd;
    }
  }
}

double rms_of(const Mat3& m, const double* pts, int64_t n, int iterations) {
  double buf[kChunk];
  double acc[2] = {0, 0};
  for (int64_t start = 0; start < n; start += kChunk) {
    const int64_t len = std::min(kChunk, n - start);
    distances(m.data(), pts + 2 * start, len, iterations, buf);
    int64_t i = 0;
    for (; i + 1 < len; i += 2) {
      acc[0] += buf[i] * buf[i];
      acc[1] += buf[i + 1] * buf[i + 1];
    }
    if (i < len) acc[0] += buf[i] * buf[i];
  }
  return std::sqrt((acc[0] + acc[1]) / n);
}

// How far the points go round a thin ellipse (see fitting.exactness.thin_coverage): the smaller extent along
// the major axis in units of the semi-major axis, and the number of 30-degree sectors of the
// parametric angle holding points (counted only when the extent reaches min_reach, else -1).
void thin_coverage(const Mat3& m, const double* pts, int64_t n, double min_reach, double* reach, int64_t* sectors) {
  const double a = m[0], b = m[1], c = m[4], d = m[2], e = m[5], f = m[8];
  const double det = a * c - b * b;
  const double cx = (b * e - c * d) / det, cy = (b * d - a * e) / det;
  const double k = f + d * cx + e * cy;
  const double root = std::sqrt(((a - c) / 2) * ((a - c) / 2) + b * b);
  const double major = std::sqrt(-k / ((a + c) / 2 - root));
  const double minor = std::sqrt(-k / ((a + c) / 2 + root));
  const double theta = 0.5 * std::atan2(2 * b, a - c) + kPi / 2;
  const double ct = std::cos(theta), st = std::sin(theta);
  double umax = -kInf, umin = kInf;
  for (int64_t i = 0; i < n; ++i) {
    const double dx = pts[2 * i] - cx, dy = pts[2 * i + 1] - cy;
    const double u = (dx * ct + dy * st) / major;
    umax = std::max(umax, u);
    umin = std::min(umin, u);
  }
  const double ends = std::min(umax, -umin);
  *reach = ends;
  *sectors = -1;
  if (!(ends >= min_reach)) return;
  bool hit[kSectors] = {};
  for (int64_t i = 0; i < n; ++i) {
    const double dx = pts[2 * i] - cx, dy = pts[2 * i + 1] - cy;
    const double u = (dx * ct + dy * st) / major, v = (dy * ct - dx * st) / minor;
    const double angle = std::atan2(v, u);
    const double pos = (angle + kPi) * (kSectors / (2 * kPi));
    int sector = std::isfinite(pos) ? int(pos) : 0;
    sector = std::clamp(sector, 0, kSectors - 1);
    hit[sector] = true;
  }
  int64_t count = 0;
  for (bool h : hit) count += h;
  *sectors = count;
}

// Rank-5 pseudo-inverse of the symmetric 6x6 a (its smallest eigenvalue dropped; see fitting.methods.pinv5).
Mat6 pinv5(const double* a) {
  Vec6 lam;
  Mat6 u, out = {};
  eigh<6>(a, lam.data(), u.data());
  const double floor = 1e-300 + 1e-15 * std::fabs(lam[5]);
  for (int k = 1; k < 6; ++k) {
    const double inv = 1.0 / std::max(lam[k], floor);
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) out[i * 6 + j] += u[i * 6 + k] * inv * u[j * 6 + k];
  }
  return out;
}

// Pseudo-inverse of a = P M P (P = I - theta theta^T) as P (a + theta theta^T)^-1 P by Cholesky
// (see fitting.covariance._pinv_off); pinv5 where the factorisation fails or a pivot is below 1e-6 of the largest.
Mat6 pinv_off(const Mat6& a, const Vec6& theta) {
  Mat6 low = {};
  bool ok = true;
  for (int j = 0; j < 6 && ok; ++j) {
    double diag = a[j * 6 + j] + theta[j] * theta[j];
    for (int k = 0; k < j; ++k) diag -= low[j * 6 + k] * low[j * 6 + k];
    if (!(diag > 0)) {
      ok = false;
      break;
    }
    low[j * 6 + j] = std::sqrt(diag);
    for (int i = j + 1; i < 6; ++i) {
      double v = a[i * 6 + j] + theta[i] * theta[j];
      for (int k = 0; k < j; ++k) v -= low[i * 6 + k] * low[j * 6 + k];
      low[i * 6 + j] = v / low[j * 6 + j];
    }
  }
  if (ok) {
    double lo = kInf, hi = 0;
    for (int i = 0; i < 6; ++i) {
      lo = std::min(lo, std::fabs(low[i * 6 + i]));
      hi = std::max(hi, std::fabs(low[i * 6 + i]));
    }
    ok = lo > 1e-6 * hi;
  }
  if (!ok) return pinv5(a.data());
  // L X = P by forward substitution; a^+ = X^T X.
  Mat6 x;
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) {
      double v = double(i == j) - theta[i] * theta[j];
      for (int k = 0; k < i; ++k) v -= low[i * 6 + k] * x[k * 6 + j];
      x[i * 6 + j] = v / low[i * 6 + i];
    }
  Mat6 out;
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) {
      double v = 0;
      for (int k = 0; k < 6; ++k) v += x[k * 6 + i] * x[k * 6 + j];
      out[i * 6 + j] = v;
    }
  return out;
}

// First-order covariance (6x6) of the pixel coefficient vector of the unit-Frobenius conic m fitted
// to a set with moments s, noise variance sigma2 (px^2) and count points (see fitting.covariance._covariances).
Mat6 covariance_of(const Mat3& mat, const Moments& s, double sigma2, int64_t count) {
  const Tables& tb = tables();
  const double t[9] = {1 / s.scale, 0, -s.cx / s.scale, 0, 1 / s.scale, -s.cy / s.scale, 0, 0, 1};
  const double t_inv[9] = {s.scale, 0, s.cx, 0, s.scale, s.cy, 0, 0, 1};
  // The conic in normalised coordinates: t_inv^T mat t_inv.
  double tmp[9], cn[9];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double v = 0;
      for (int k = 0; k < 3; ++k) v += mat[i * 3 + k] * t_inv[k * 3 + j];
      tmp[i * 3 + j] = v;
    }
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double v = 0;
      for (int k = 0; k < 3; ++k) v += t_inv[k * 3 + i] * tmp[k * 3 + j];
      cn[i * 3 + j] = v;
    }
  Vec6 theta = {cn[0], cn[1], cn[4], cn[2], cn[5], cn[8]};
  double norm = 0;
  for (double v : theta) norm += v * v;
  norm = std::sqrt(norm);
  for (double& v : theta) v /= norm;
  Mat6 m, proj, pmp;
  scatter(s, m.data());
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) proj[i * 6 + j] = double(i == j) - theta[i] * theta[j];
  {
    Mat6 mp;
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) {
        double v = 0;
        for (int k = 0; k < 6; ++k) v += m[i * 6 + k] * proj[k * 6 + j];
        mp[i * 6 + j] = v;
      }
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) {
        double v = 0;
        for (int k = 0; k < 6; ++k) v += proj[i * 6 + k] * mp[k * 6 + j];
        pmp[i * 6 + j] = v;
      }
  }
  const Mat6 m5 = pinv_off(pmp, theta);
  // meat = mean(w_a xi_a xi_a^T) = sum_s w_s weighted[s], w_s = theta^T V0COEF[:, :, s] theta.
  Mat6 meat = {};
  for (int l = 0; l < 6; ++l) {
    double w = 0;
    for (int a = 0; a < 6; ++a)
      for (int b = 0; b < 6; ++b) w += theta[a] * tb.v0_coef[a][b][l] * theta[b];
    if (w == 0) continue;
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j)
        meat[i * 6 + j] += w * double(kLow[l].c * kXi[i].c * kXi[j].c) *
                           moment(s.mom, kLow[l].p + kXi[i].p + kXi[j].p, kLow[l].q + kXi[i].q + kXi[j].q);
  }
  Mat6 v_theta;
  {
    Mat6 mm;
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) {
        double v = 0;
        for (int k = 0; k < 6; ++k) v += meat[i * 6 + k] * m5[k * 6 + j];
        mm[i * 6 + j] = v;
      }
    const double factor = sigma2 / (s.scale * s.scale) / double(count);
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) {
        double v = 0;
        for (int k = 0; k < 6; ++k) v += m5[i * 6 + k] * mm[k * 6 + j];
        v_theta[i * 6 + j] = factor * v;
      }
  }
  // lin: theta (normalised) -> raw pixel coefficients (a, 2b, c, 2d, 2e, f) of t^T C(theta) t.
  static const int sym[9] = {0, 1, 3, 1, 2, 4, 3, 4, 5};
  static const int upper[6] = {0, 1, 4, 2, 5, 8};
  static const double twice[6] = {1, 2, 1, 2, 2, 1};
  Mat6 lin;
  for (int col = 0; col < 6; ++col) {
    double basis[9], bt[9], out[9];
    for (int i = 0; i < 9; ++i) basis[i] = sym[i] == col ? 1.0 : 0.0;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        double v = 0;
        for (int k = 0; k < 3; ++k) v += basis[i * 3 + k] * t[k * 3 + j];
        bt[i * 3 + j] = v;
      }
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        double v = 0;
        for (int k = 0; k < 3; ++k) v += t[k * 3 + i] * bt[k * 3 + j];
        out[i * 3 + j] = v;
      }
    for (int r = 0; r < 6; ++r) lin[r * 6 + col] = out[upper[r]] * twice[r];
  }
  static const double weight[6] = {1.0, 0.5, 1.0, 0.5, 0.5, 1.0};  // ||C||_F^2 = c^T W c
  double c_raw[6], g[6], cnorm = 0;
  for (int i = 0; i < 6; ++i) {
    double v = 0;
    for (int k = 0; k < 6; ++k) v += lin[i * 6 + k] * theta[k];
    c_raw[i] = v;
    cnorm += weight[i] * v * v;
  }
  cnorm = std::sqrt(cnorm);
  for (int i = 0; i < 6; ++i) g[i] = c_raw[i] / cnorm;
  Mat6 full;  // Jacobian of the unit-Frobenius normalisation times lin
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) {
      double v = 0;
      for (int k = 0; k < 6; ++k) v += ((double(i == k) - g[i] * weight[k] * g[k]) / cnorm) * lin[k * 6 + j];
      full[i * 6 + j] = v;
    }
  Mat6 fv, cov;
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) {
      double v = 0;
      for (int k = 0; k < 6; ++k) v += full[i * 6 + k] * v_theta[k * 6 + j];
      fv[i * 6 + j] = v;
    }
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) {
      double v = 0;
      for (int k = 0; k < 6; ++k) v += fv[i * 6 + k] * full[j * 6 + k];
      cov[i * 6 + j] = v;
    }
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < i; ++j) cov[i * 6 + j] = cov[j * 6 + i] = (cov[i * 6 + j] + cov[j * 6 + i]) / 2;
  return cov;
}

// ---------------------------------------------------------------------------
// Input checks (ValueError with the reason).

using Doubles = py::array_t<double, py::array::c_style>;
using Ints = py::array_t<int64_t, py::array::c_style>;

void fail(const std::string& what) { throw py::value_error(what); }

std::string shape_of(const py::array& a) {
  std::string s = "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

Doubles doubles(const py::object& obj, const char* name) {
  if (!py::isinstance<py::array>(obj)) fail(std::string(name) + " must be a numpy array");
  py::array arr = obj.cast<py::array>();
  if (!arr.dtype().is(py::dtype::of<double>())) fail(std::string(name) + " must be float64, got " + std::string(py::str(arr.dtype())));
  return Doubles::ensure(arr);  // C-contiguous copy only when strided
}

Ints ints(const py::object& obj, const char* name) {
  if (!py::isinstance<py::array>(obj)) fail(std::string(name) + " must be a numpy array");
  py::array arr = obj.cast<py::array>();
  if (!arr.dtype().is(py::dtype::of<int64_t>())) fail(std::string(name) + " must be int64, got " + std::string(py::str(arr.dtype())));
  return Ints::ensure(arr);
}

void check_finite(const Doubles& a, const char* name) {
  const double* p = a.data();
  for (py::ssize_t i = 0; i < a.size(); ++i)
    if (!std::isfinite(p[i])) fail(std::string(name) + " have NaN or infinite values");
}

// Points (n, 2) finite and offsets from 0 to n with at least min_count points per set.
struct Sets {
  Doubles points;
  Ints offsets;
  int64_t k;
  const double* pts(int64_t i) const { return points.data() + 2 * offsets.data()[i]; }
  int64_t count(int64_t i) const { return offsets.data()[i + 1] - offsets.data()[i]; }
};

Sets checked_sets(const py::object& points_obj, const py::object& offsets_obj, int64_t min_count) {
  Sets s{doubles(points_obj, "points"), ints(offsets_obj, "offsets"), 0};
  if (s.points.ndim() != 2 || s.points.shape(1) != 2) fail("points must have shape (n, 2), got " + shape_of(s.points));
  check_finite(s.points, "points");
  const int64_t n = s.points.shape(0);
  if (s.offsets.ndim() != 1 || s.offsets.shape(0) < 1) fail("offsets must be 1-D with one more entry than point sets, got " + shape_of(s.offsets));
  const int64_t* off = s.offsets.data();
  s.k = s.offsets.shape(0) - 1;
  if (off[0] != 0 || off[s.k] != n) fail("offsets must run from 0 to " + std::to_string(n) + ", got " + std::to_string(off[0]) + " to " + std::to_string(off[s.k]));
  for (int64_t i = 0; i < s.k; ++i)
    if (off[i + 1] - off[i] < min_count)
      fail("each point set needs at least " + std::to_string(min_count) + " points, set " + std::to_string(i) + " has " + std::to_string(off[i + 1] - off[i]));
  return s;
}

// Per-set moments given from Python (SetMoments fields).
std::vector<Moments> checked_moments(const py::object& centre_obj, const py::object& scale_obj, const py::object& valid_obj,
                                     const py::object& moments_obj, int64_t k) {
  Doubles centre = doubles(centre_obj, "centre"), scale = doubles(scale_obj, "scale"), mom = doubles(moments_obj, "moments");
  if (!py::isinstance<py::array>(valid_obj)) fail("valid must be a numpy array");
  py::array valid_arr = valid_obj.cast<py::array>();
  if (!valid_arr.dtype().is(py::dtype::of<bool>())) fail("valid must be bool, got " + std::string(py::str(valid_arr.dtype())));
  auto valid = py::array_t<bool, py::array::c_style>::ensure(valid_arr);
  if (centre.ndim() != 2 || centre.shape(0) != k || centre.shape(1) != 2) fail("centre must have shape (" + std::to_string(k) + ", 2), got " + shape_of(centre));
  if (scale.ndim() != 1 || scale.shape(0) != k) fail("scale must have shape (" + std::to_string(k) + ",), got " + shape_of(scale));
  if (valid.ndim() != 1 || valid.shape(0) != k) fail("valid must have shape (" + std::to_string(k) + ",), got " + shape_of(valid));
  if (mom.ndim() != 2 || mom.shape(0) != k || mom.shape(1) != kMoments) fail("moments must have shape (" + std::to_string(k) + ", 28), got " + shape_of(mom));
  check_finite(centre, "centre");
  check_finite(scale, "scale");
  check_finite(mom, "moments");
  std::vector<Moments> out(k);
  for (int64_t i = 0; i < k; ++i) {
    out[i].cx = centre.data()[2 * i];
    out[i].cy = centre.data()[2 * i + 1];
    out[i].scale = scale.data()[i];
    if (!(out[i].scale > 0)) fail("scale must be positive, set " + std::to_string(i) + " has " + std::to_string(out[i].scale));
    out[i].valid = valid.data()[i];
    std::copy(mom.data() + kMoments * i, mom.data() + kMoments * (i + 1), out[i].mom);
  }
  return out;
}

template <typename T>
py::array_t<T> empty(std::initializer_list<py::ssize_t> shape) {
  return py::array_t<T>(std::vector<py::ssize_t>(shape));
}

py::tuple moments_to_python(const std::vector<Moments>& ms, const std::vector<double>& ratios) {
  const int64_t k = int64_t(ms.size());
  auto centre = empty<double>({k, 2});
  auto scale = empty<double>({k});
  auto valid = empty<bool>({k});
  auto mom = empty<double>({k, kMoments});
  auto ratio = empty<double>({k});
  for (int64_t i = 0; i < k; ++i) {
    centre.mutable_data()[2 * i] = ms[i].cx;
    centre.mutable_data()[2 * i + 1] = ms[i].cy;
    scale.mutable_data()[i] = ms[i].scale;
    valid.mutable_data()[i] = ms[i].valid;
    std::copy(ms[i].mom, ms[i].mom + kMoments, mom.mutable_data() + kMoments * i);
    ratio.mutable_data()[i] = ratios[i];
  }
  return py::make_tuple(centre, scale, valid, mom, ratio);
}

// ---------------------------------------------------------------------------
// Entry points.

py::tuple py_set_moments(const py::object& points, const py::object& offsets) {
  const Sets sets = checked_sets(points, offsets, 5);
  std::vector<Moments> ms(sets.k);
  std::vector<double> ratios(sets.k);
  {
    py::gil_scoped_release release;
    for (int64_t i = 0; i < sets.k; ++i) {
      ms[i] = set_moments_of(sets.pts(i), sets.count(i));
      ratios[i] = scatter_of(ms[i]).ratio;
    }
  }
  return moments_to_python(ms, ratios);
}

py::array_t<double> py_eigen_ratios(const py::object& centre, const py::object& scale, const py::object& valid,
                                    const py::object& moments) {
  Doubles sc = doubles(scale, "scale");
  const std::vector<Moments> ms = checked_moments(centre, scale, valid, moments, sc.ndim() == 1 ? sc.shape(0) : -1);
  auto out = empty<double>({int64_t(ms.size())});
  for (size_t i = 0; i < ms.size(); ++i) out.mutable_data()[i] = scatter_of(ms[i]).ratio;
  return out;
}

enum Method { kHyper = 0, kTaubin = 1, kDirect = 2 };

py::dict py_conic_fits(const py::object& points, const py::object& offsets, int method, bool ellipse_fallback,
                       bool screen, double max_eigen_ratio, double min_minor_axis, double thin_minor_axis,
                       double thin_end_reach, int64_t thin_sectors, int iterations) {
  if (method < kHyper || method > kDirect) fail("method must be 0 (hyper), 1 (taubin) or 2 (direct), got " + std::to_string(method));
  if (iterations < 1) fail("iterations must be at least 1, got " + std::to_string(iterations));
  const Sets sets = checked_sets(points, offsets, 5);
  const int64_t k = sets.k;
  std::vector<Moments> ms(k);
  std::vector<double> ratios(k);
  auto mats = empty<double>({k, 3, 3});
  auto direct = empty<bool>({k});
  auto minor = empty<double>({k});
  auto radius = empty<double>({k});
  auto rms = empty<double>({k});
  auto reach = empty<double>({k});
  auto sectors = empty<int64_t>({k});
  {
    py::gil_scoped_release release;
    double* mat_out = mats.mutable_data();
    for (int64_t i = 0; i < k; ++i) {
      const double* pts = sets.pts(i);
      const int64_t n = sets.count(i);
      const Moments& s = ms[i] = set_moments_of(pts, n);
      const Scatter sc = scatter_of(s);
      const double ratio = ratios[i] = sc.ratio;
      Mat3 mat;
      mat.fill(kNaN);
      bool used_direct = false;
      double mn = kNaN;
      if (s.valid && (!screen || ratio <= max_eigen_ratio)) {
        const Vec6 th = method == kHyper ? theta_hyper(s, sc, n) : method == kTaubin ? theta_taubin(sc) : theta_reduced(sc.m.data(), true);
        mat = to_pixels(th, s);
        mn = minor_axis(mat);
        if (ellipse_fallback && std::isnan(mn)) {
          mat = to_pixels(theta_reduced(sc.m.data(), true), s);
          used_direct = true;
          mn = minor_axis(mat);
        }
      }
      const bool ok = s.valid && all_finite(mat);
      if (!ok) {
        mat.fill(kNaN);
        mn = kNaN;
      }
      bool todo = ok;
      if (screen) todo = ok && ratio <= max_eigen_ratio && (std::isnan(mn) || mn >= min_minor_axis);
      double r = kNaN;
      int64_t sec = -1;
      if (todo && mn < thin_minor_axis) {
        thin_coverage(mat, pts, n, thin_end_reach, &r, &sec);
        if (screen && !(r >= thin_end_reach && sec >= thin_sectors)) todo = false;
      }
      double res = ok ? kNaN : kInf;
      if (screen && s.valid && !(ratio <= max_eigen_ratio)) res = kNaN;  // not fitted: skipped, not failed
      if (todo) res = rms_of(mat, pts, n, iterations);
      std::copy(mat.begin(), mat.end(), mat_out + 9 * i);
      direct.mutable_data()[i] = used_direct;
      minor.mutable_data()[i] = mn;
      radius.mutable_data()[i] = ok ? mean_radius(mat) : kNaN;
      rms.mutable_data()[i] = res;
      reach.mutable_data()[i] = r;
      sectors.mutable_data()[i] = sec;
    }
  }
  py::tuple m = moments_to_python(ms, ratios);
  py::dict out;
  out["centre"] = m[0];
  out["scale"] = m[1];
  out["valid"] = m[2];
  out["moments"] = m[3];
  out["eigen_ratio"] = m[4];
  out["matrices"] = mats;
  out["direct"] = direct;
  out["minor"] = minor;
  out["radius"] = radius;
  out["rms"] = rms;
  out["end_reach"] = reach;
  out["sectors"] = sectors;
  return out;
}

py::tuple py_invariant_fits(const py::object& points, const py::object& offsets, const py::object& centre,
                            const py::object& scale, const py::object& valid, const py::object& moments, int iterations) {
  if (iterations < 1) fail("iterations must be at least 1, got " + std::to_string(iterations));
  const Sets sets = checked_sets(points, offsets, 5);
  const int64_t k = sets.k;
  const std::vector<Moments> ms = checked_moments(centre, scale, valid, moments, k);
  auto mats = empty<double>({k, 3, 3});
  auto rms = empty<double>({k});
  {
    py::gil_scoped_release release;
    for (int64_t i = 0; i < k; ++i) {
      const Moments& s = ms[i];
      Mat3 mat;
      mat.fill(kNaN);
      if (s.valid) {
        Mat6 m;
        scatter(s, m.data());
        mat = to_pixels(theta_reduced(m.data(), false), s);
      }
      const bool ok = s.valid && all_finite(mat);
      if (!ok) mat.fill(kNaN);
      rms.mutable_data()[i] = ok ? rms_of(mat, sets.pts(i), sets.count(i), iterations) : kInf;
      std::copy(mat.begin(), mat.end(), mats.mutable_data() + 9 * i);
    }
  }
  return py::make_tuple(mats, rms);
}

py::array_t<double> py_distances(const py::object& matrices, const py::object& points, const py::object& offsets,
                                 int iterations) {
  if (iterations < 1) fail("iterations must be at least 1, got " + std::to_string(iterations));
  const Sets sets = checked_sets(points, offsets, 0);
  Doubles mats = doubles(matrices, "matrices");
  if (mats.ndim() != 3 || mats.shape(0) != sets.k || mats.shape(1) != 3 || mats.shape(2) != 3)
    fail("matrices must have shape (" + std::to_string(sets.k) + ", 3, 3), got " + shape_of(mats));
  auto out = empty<double>({sets.points.shape(0)});
  {
    py::gil_scoped_release release;
    const int64_t* off = sets.offsets.data();
    for (int64_t i = 0; i < sets.k; ++i)
      distances(mats.data() + 9 * i, sets.pts(i), sets.count(i), iterations, out.mutable_data() + off[i]);
  }
  return out;
}

py::array_t<double> py_covariances(const py::object& matrices, const py::object& counts_obj, const py::object& centre,
                                   const py::object& scale, const py::object& valid, const py::object& moments,
                                   const py::object& rms_obj) {
  Ints counts = ints(counts_obj, "counts");
  if (counts.ndim() != 1) fail("counts must be 1-D, got " + shape_of(counts));
  const int64_t k = counts.shape(0);
  const std::vector<Moments> ms = checked_moments(centre, scale, valid, moments, k);
  Doubles mats = doubles(matrices, "matrices"), rms = doubles(rms_obj, "rms");
  if (mats.ndim() != 3 || mats.shape(0) != k || mats.shape(1) != 3 || mats.shape(2) != 3)
    fail("matrices must have shape (" + std::to_string(k) + ", 3, 3), got " + shape_of(mats));
  if (rms.ndim() != 1 || rms.shape(0) != k) fail("rms must have shape (" + std::to_string(k) + ",), got " + shape_of(rms));
  auto out = empty<double>({k, 6, 6});
  {
    py::gil_scoped_release release;
    for (int64_t i = 0; i < k; ++i) {
      Mat3 mat;
      std::copy(mats.data() + 9 * i, mats.data() + 9 * (i + 1), mat.begin());
      const double r = rms.data()[i];
      const int64_t n = counts.data()[i];
      Mat6 cov;
      if (ms[i].valid && all_finite(mat) && std::isfinite(r) && n > 0) {
        const double sigma2 = r * r * double(n) / double(std::max<int64_t>(n - 5, 1));
        cov = covariance_of(mat, ms[i], sigma2, n);
      } else {
        cov.fill(kNaN);
      }
      std::copy(cov.begin(), cov.end(), out.mutable_data() + 36 * i);
    }
  }
  return out;
}

}  // namespace

PYBIND11_MODULE(_conic_kernel, mod) {
  mod.doc() =
      "Compiled conic fits of many point sets per call (the numpy code of invariant_recognition.detection.fitting is "
      "the reference).  Bad input raises ValueError with the reason.";
  mod.def("set_moments", &py_set_moments, py::arg("points"), py::arg("offsets"),
          "(centre (k, 2), scale (k,), valid (k,), moments (k, 28), eigen_ratio (k,)) of the point sets.");
  mod.def("eigen_ratios", &py_eigen_ratios, py::arg("centre"), py::arg("scale"), py::arg("valid"), py::arg("moments"),
          "(k,) scatter eigenvalue ratios of sets given by their moments.");
  mod.def("conic_fits", &py_conic_fits, py::arg("points"), py::arg("offsets"), py::arg("method"),
          py::arg("ellipse_fallback"), py::arg("screen"), py::arg("max_eigen_ratio"), py::arg("min_minor_axis"),
          py::arg("thin_minor_axis"), py::arg("thin_end_reach"), py::arg("thin_sectors"), py::arg("iterations") = 4,
          "Conic fits of the point sets with residuals, screening and thin-ellipse coverage (a dict of arrays).");
  mod.def("invariant_fits", &py_invariant_fits, py::arg("points"), py::arg("offsets"), py::arg("centre"),
          py::arg("scale"), py::arg("valid"), py::arg("moments"), py::arg("iterations") = 4,
          "(matrices (k, 3, 3), rms (k,)) of the affine-invariant fits of the sets with the given moments.");
  mod.def("covariances", &py_covariances, py::arg("matrices"), py::arg("counts"), py::arg("centre"), py::arg("scale"),
          py::arg("valid"), py::arg("moments"), py::arg("rms"),
          "(k, 6, 6) first-order covariances of the unit-Frobenius conics' pixel coefficient vectors (NaN for "
          "invalid sets, non-finite conics or residuals).");
  mod.def("distances", &py_distances, py::arg("matrices"), py::arg("points"), py::arg("offsets"),
          py::arg("iterations") = 4, "(n,) signed orthogonal distances (px) of each set's points to its conic.");
}
