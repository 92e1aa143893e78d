// The core's general dense QP (dense_qp.hpp): the dual active-set method of Goldfarb and Idnani
// (Math. Programming 27, 1983), with the working set factorised as
//
//     H = L Lᵀ,   L⁻¹ N = Q [R; 0],   J = L⁻ᵀ Q = [J₁ J₂]
//
// for the normals N of the q constraints held (each as the inequality ñᵀx ≥ β of its active side).
// Then J Jᵀ = H⁻¹, Nᵀ J₁ = Rᵀ and Nᵀ J₂ = 0: J₂ spans the working set's null space in H's metric,
// and a constraint joins it by one Householder reflection of J's columns and leaves it by Givens
// rotations of J's columns and R's rows, O(n²) each.
//
// The iterate is always the optimum of the QP with the working set's rows held as equalities,
// with multipliers u ≥ 0 (dual feasible): H x + c = Σ u_j ñ_j. Each iteration takes the most
// violated constraint p, moves along the primal direction z = J₂J₂ᵀ ñ_p (that keeps the working
// set's rows) and the dual one r = R⁻¹J₁ᵀ ñ_p, and either reaches p's boundary (p joins the
// working set) or first drives the multiplier of a held constraint to zero (it leaves). No step in
// either direction (z = 0 and no r_j > 0) proves the QP infeasible.
//
// Equalities (A's rows, and two-sided rows or bounds whose sides coincide) join first and never
// leave; those linearly dependent on earlier ones are checked for consistency and left out. The
// previous solve's inequality working set (same sizes) joins next, then leaves again wherever its
// multiplier comes out negative: a warm start that is exact whatever the new data. The answer is
// refined on the final working set from the unfactorised data (one Newton correction of the
// equality-constrained KKT system), so round-off of the updates does not accumulate into it.
#include "dense_qp.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <Eigen/Jacobi>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

namespace ikt {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
// A constraint whose normal lies in the span of the working set's normals (relative to its
// length in H⁻¹'s metric, below this) is linearly dependent on them.
constexpr double kDependent = 1e-10;

enum Kind : char { kNone = 0, kEquality = 1, kInequality = 2 };

// Givens rotation (c, s) with [c s; −s c] [a; b] = [h; 0]
inline void givens(double a, double b, double& c, double& s, double& h) {
  const double big = std::max(std::abs(a), std::abs(b));
  if (big == 0.0) {
    c = 1.0, s = 0.0, h = 0.0;
    return;
  }
  const double ra = a / big, rb = b / big;
  h = big * std::sqrt(ra * ra + rb * rb);
  c = a / h, s = b / h;
}

// columns (a, b) of M ← (c·a + s·b, −s·a + c·b), vectorised by Eigen
inline void rotate_columns(Eigen::MatrixXd& M, Eigen::Index a, Eigen::Index b, double c, double s) {
  M.applyOnTheRight(a, b, Eigen::JacobiRotation<double>(c, -s));
}

}  // namespace

const char* status_name(QPStatus status) {
  switch (status) {
    case QPStatus::Solved: return "solved";
    case QPStatus::Infeasible: return "infeasible";
    case QPStatus::IterationLimit: return "iteration limit";
    case QPStatus::NotFinite: return "not finite";
    case QPStatus::NotConvex: return "not convex";
  }
  return "unknown";
}

struct DenseQP::Impl {
  double tolerance;
  int max_iterations_setting;
  double proximal = 0.0;

  // the problem being solved (pointers valid during solve())
  int n = 0, mA = 0, mG = 0, m = 0;  // m = mA + mG + n constraints: A's rows, G's rows, the bounds
  const Eigen::MatrixXd* A = nullptr;
  const Eigen::MatrixXd* G = nullptr;
  std::vector<char> kind;
  Eigen::VectorXd lo, up, norm;  // per constraint: its sides (an equality: lo = up) and ‖row‖

  Eigen::MatrixXd Hreg;  // H (+ εI with the proximal term)
  Eigen::LLT<Eigen::MatrixXd> llt;

  // the working set: q constraints, (constraint, side): side +1 holds ñ = row, β = lo; −1 holds ñ = −row, β = −up
  int q = 0, q_equalities = 0;
  std::vector<int> act_k, act_s;
  std::vector<signed char> held;  // per constraint: its side in the working set, 0 when not held
  Eigen::MatrixXd J, R;
  Eigen::VectorXd u;

  // warm start: the last solve's inequality working set, and the sizes it is valid for
  std::vector<std::pair<int, int>> warm;
  int warm_n = -1, warm_mA = -1, warm_mG = -1;

  // results
  Eigen::VectorXd y, z, z_box;
  int iterations = 0, outer_iterations = 0;

  // scratch
  Eigen::VectorXd d, r, dx, du, g, h, values, x_prev, c_eff, hv, hw;
  bool diagonal = false;  // H diagonal: L⁻ᵀ is too
  std::vector<int> dependent;

  Impl(double tol, int max_it) : tolerance(tol), max_iterations_setting(max_it) {}

  // ñᵀ x of constraint k, without its side's sign
  double value(int k, const Eigen::VectorXd& x) const {
    if (k < mA) return A->row(k).dot(x);
    if (k < mA + mG) return G->row(k - mA).dot(x);
    return x[k - mA - mG];
  }

  // d = Jᵀ (s · row_k)
  void project(int k, int s, Eigen::VectorXd& out) const {
    if (k < mA) {
      out.noalias() = J.transpose() * A->row(k).transpose();
    } else if (k < mA + mG) {
      out.noalias() = J.transpose() * G->row(k - mA).transpose();
    } else {
      out = J.row(k - mA - mG).transpose();
    }
    if (s < 0) out = -out;
  }

  double beta(int k, int s) const { return s > 0 ? lo[k] : -up[k]; }

  // the violation (β − ñᵀx, > 0 when violated) of constraint k's side s
  double violation(int k, int s, const Eigen::VectorXd& x) const {
    const double v = value(k, x);
    return s > 0 ? lo[k] - v : v - up[k];
  }

  // Adds the constraint whose projection is d (rotated in place) to the factorisation; false
  // (nothing changed) when it is linearly dependent on the working set.
  bool add(Eigen::VectorXd& vec) {
    const double total = vec.norm();
    const double rest = vec.tail(n - q).norm();
    if (q >= n || !(rest > kDependent * total)) return false;
    // zero vec[q+1..n) into vec[q] by one Householder reflection P = I − τ v vᵀ of J's last n − q
    // columns (J ← J P keeps J Jᵀ = H⁻¹; P maps vec's tail to −sign(vec[q]) ‖tail‖ e₁)
    const int p = n - q;
    if (p > 1) {
      const double alpha = vec[q] > 0.0 ? -rest : rest;
      hv = vec.tail(p);
      hv[0] -= alpha;
      const double tau = 2.0 / hv.squaredNorm();
      hw.noalias() = J.rightCols(p) * hv;
      J.rightCols(p).noalias() -= (tau * hw) * hv.transpose();
      vec.tail(p).setZero();
      vec[q] = alpha;
    }
    if (vec[q] < 0.0) {  // R's diagonal positive
      vec[q] = -vec[q];
      J.col(q) = -J.col(q);
    }
    R.col(q).head(q + 1) = vec.head(q + 1);
    ++q;
    return true;
  }

  void push(int k, int s, double multiplier) {
    act_k[q - 1] = k, act_s[q - 1] = s, u[q - 1] = multiplier;
    held[k] = static_cast<signed char>(s);
  }

  // Removes the working set's l-th constraint: R's columns shift left, and rotations of its rows
  // (and of J's columns) restore its triangle.
  void drop(int l) {
    held[act_k[l]] = 0;
    for (int j = l; j < q - 1; ++j) {
      act_k[j] = act_k[j + 1], act_s[j] = act_s[j + 1], u[j] = u[j + 1];
      R.col(j).head(j + 2) = R.col(j + 1).head(j + 2);
    }
    --q;
    for (int j = l; j < q; ++j) {
      double c, s, hyp;
      givens(R(j, j), R(j + 1, j), c, s, hyp);
      R(j, j) = hyp, R(j + 1, j) = 0.0;
      for (int col = j + 1; col < q; ++col) {
        const double a = R(j, col), b = R(j + 1, col);
        R(j, col) = c * a + s * b;
        R(j + 1, col) = -s * a + c * b;
      }
      rotate_columns(J, j, j + 1, c, s);
      if (R(j, j) < 0.0) {
        R.row(j).segment(j, q - j) = -R.row(j).segment(j, q - j);
        J.col(j) = -J.col(j);
      }
    }
  }

  // The equality-constrained KKT system of the working set, from its factorisation:
  //     H dx − Ñ du = gv,  Ñᵀ dx = hv   ⇒   dx = J₂J₂ᵀ gv + J₁R⁻ᵀ hv,  du = R⁻¹(R⁻ᵀ hv − J₁ᵀ gv)
  void kkt_solve(const Eigen::VectorXd& gv, const Eigen::VectorXd& hv, Eigen::VectorXd& ox, Eigen::VectorXd& ou) {
    d.noalias() = J.transpose() * gv;
    const auto Rq = R.topLeftCorner(q, q).triangularView<Eigen::Upper>();
    Eigen::VectorXd w = hv.head(q);
    Rq.transpose().solveInPlace(w);  // R⁻ᵀ hv
    ox.noalias() = J.rightCols(n - q) * d.tail(n - q);
    ox.noalias() += J.leftCols(q) * w;
    ou = w - d.head(q);
    Rq.solveInPlace(ou);
  }

  // x and u of the working set's equality-constrained optimum (and one refinement of it against
  // the unfactorised H, Ñ: the correction from the factorisation of the residuals)
  void working_set_optimum(const Eigen::VectorXd& c, Eigen::VectorXd& x, int refinements) {
    g = -c;
    h.resize(q);
    for (int j = 0; j < q; ++j) h[j] = beta(act_k[j], act_s[j]);
    kkt_solve(g, h, x, du);
    u.head(q) = du;
    for (int round = 0; round < refinements; ++round) {
      // gv = −(H x + c − Ñ u), hv = β − Ñᵀ x
      g.noalias() = -(Hreg * x);
      g -= c;
      for (int j = 0; j < q; ++j) {
        const int k = act_k[j], s = act_s[j];
        const double us = s * u[j];
        if (k < mA) {
          g.noalias() += us * A->row(k).transpose();
        } else if (k < mA + mG) {
          g.noalias() += us * G->row(k - mA).transpose();
        } else {
          g[k - mA - mG] += us;
        }
        h[j] = beta(k, s) - s * value(k, x);
      }
      kkt_solve(g, h, dx, du);
      x += dx;
      u.head(q) += du;
    }
  }

  // the most violated constraint side not held (by distance to its hyperplane), or −1
  int most_violated(const Eigen::VectorXd& x, int& side) {
    values.resize(m);
    if (mA) values.head(mA).noalias() = *A * x;
    if (mG) values.segment(mA, mG).noalias() = *G * x;
    values.tail(n) = x;
    int best = -1;
    double worst = tolerance;
    for (int k = 0; k < m; ++k) {
      if (kind[k] != kInequality || held[k]) continue;
      const double v = values[k];
      const double below = (lo[k] - v) / norm[k], above = (v - up[k]) / norm[k];
      if (below > worst) worst = below, best = k, side = 1;
      if (above > worst) worst = above, best = k, side = -1;
    }
    return best;
  }

  int max_iterations() const { return max_iterations_setting > 0 ? max_iterations_setting : 10 * (n + m) + 100; }

  // One strictly convex QP (Hreg factorised in llt) with linear term c, warm-started from `warm`.
  // rebuild false: the working set and its factorisation are those of the last call (same H and
  // constraints, only c changed: the proximal iterations)
  QPStatus active_set(const Eigen::VectorXd& c, Eigen::VectorXd& x, int& budget, bool rebuild) {
    if (rebuild) factorise_warm_start();
    working_set_optimum(c, x, 0);
    for (int k : dependent) {  // implied by the others: consistent, or the QP is infeasible
      if (std::abs(value(k, x) - lo[k]) > tolerance * (norm[k] + std::abs(lo[k]))) return QPStatus::Infeasible;
    }
    // the warm rows whose multiplier comes out negative leave, most negative first
    for (;;) {
      int worst = -1;
      double most = 0.0;
      for (int j = q_equalities; j < q; ++j)
        if (u[j] * norm[act_k[j]] < most) most = u[j] * norm[act_k[j]], worst = j;
      if (worst < 0) break;
      drop(worst);
      working_set_optimum(c, x, 0);
      ++iterations;
    }
    return iterate(c, x, budget);
  }

  // the equalities, then the warm start's inequalities, into the factorisation
  void factorise_warm_start() {
    if (diagonal) {
      J = Hreg.diagonal().cwiseSqrt().cwiseInverse().asDiagonal();
    } else {
      J.setIdentity(n, n);
      llt.matrixU().solveInPlace(J);  // L⁻ᵀ
    }
    R.setZero(n, n);
    u.setZero(n);
    act_k.assign(n, -1), act_s.assign(n, 0);
    held.assign(m, 0);
    q = 0;
    dependent.clear();
    for (int k = 0; k < m; ++k) {
      if (kind[k] != kEquality) continue;
      project(k, 1, d);
      if (add(d)) {
        push(k, 1, 0.0);
      } else {
        dependent.push_back(k);
      }
    }
    q_equalities = q;
    for (const auto& [k, s] : warm) {
      if (k >= m || kind[k] != kInequality || held[k] || !std::isfinite(beta(k, s))) continue;
      project(k, s, d);
      if (add(d)) push(k, s, 0.0);
    }
  }

  // Goldfarb–Idnani's iterations from a dual-feasible working set
  QPStatus iterate(const Eigen::VectorXd& c, Eigen::VectorXd& x, int& budget) {
    bool refined = false;
    for (;;) {
      int s = 0;
      const int k = most_violated(x, s);
      if (k < 0) {
        if (refined) return QPStatus::Solved;
        // polish on this working set, then check again (round-off of the updates may hide a violation)
        working_set_optimum(c, x, 1);
        refined = true;
        continue;
      }
      refined = false;
      double u_p = 0.0;  // p's multiplier, grown by the dual steps
      for (;;) {
        if (--budget < 0) return QPStatus::IterationLimit;
        ++iterations;
        project(k, s, d);
        const double total2 = d.squaredNorm();
        const double rest2 = q < n ? d.tail(n - q).squaredNorm() : 0.0;
        const bool can_move = rest2 > kDependent * kDependent * total2;
        r = d.head(q);
        R.topLeftCorner(q, q).triangularView<Eigen::Upper>().solveInPlace(r);
        // dual step length: the first held inequality whose multiplier reaches zero
        double t1 = kInf;
        int leaving = -1;
        const double r_small = 1e-14 * (r.size() ? r.cwiseAbs().maxCoeff() : 0.0);
        for (int j = q_equalities; j < q; ++j) {
          if (r[j] > r_small) {
            const double t = u[j] / r[j];
            if (t < t1) t1 = t, leaving = j;
          }
        }
        // primal step length: to p's boundary
        const double t2 = can_move ? std::max(violation(k, s, x), 0.0) / rest2 : kInf;
        if (!std::isfinite(t1) && !std::isfinite(t2)) return QPStatus::Infeasible;
        const double t = std::min(t1, t2);
        if (std::isfinite(t2)) x.noalias() += t * (J.rightCols(n - q) * d.tail(n - q));
        u.head(q) -= t * r;
        u_p += t;
        if (t2 <= t1) {
          add(d);
          push(k, s, u_p);
          break;
        }
        drop(leaving);
      }
    }
  }

  // fills y, z, z_box from the working set: KKT H x + c + Aᵀy + Gᵀz + z_box = 0
  void multipliers() {
    y.setZero(mA), z.setZero(mG), z_box.setZero(n);
    for (int j = 0; j < q; ++j) {
      const int k = act_k[j];
      const double value = -act_s[j] * u[j];
      if (k < mA) {
        y[k] = value;
      } else if (k < mA + mG) {
        z[k - mA] = value;
      } else {
        z_box[k - mA - mG] = value;
      }
    }
  }

  void remember_working_set() {
    warm.clear();
    for (int j = q_equalities; j < q; ++j) warm.emplace_back(act_k[j], act_s[j]);
    warm_n = n, warm_mA = mA, warm_mG = mG;
  }
};

DenseQP::DenseQP(double tolerance, int max_iterations) : impl_(std::make_unique<Impl>(tolerance, max_iterations)) {}
DenseQP::~DenseQP() = default;
DenseQP::DenseQP(DenseQP&&) noexcept = default;
DenseQP& DenseQP::operator=(DenseQP&&) noexcept = default;

const Eigen::VectorXd& DenseQP::y() const { return impl_->y; }
const Eigen::VectorXd& DenseQP::z() const { return impl_->z; }
const Eigen::VectorXd& DenseQP::z_box() const { return impl_->z_box; }
int DenseQP::iterations() const { return impl_->iterations; }
int DenseQP::proximal_iterations() const { return impl_->outer_iterations; }
void DenseQP::set_proximal(double epsilon) {
  if (!(epsilon >= 0.0) || !std::isfinite(epsilon)) throw std::invalid_argument("proximal weight must be finite and ≥ 0");
  impl_->proximal = epsilon;
}
double DenseQP::proximal() const { return impl_->proximal; }
void DenseQP::reset() {
  impl_->warm.clear();
  impl_->warm_n = -1;
}

QPStatus DenseQP::solve(const Eigen::MatrixXd& H, const Eigen::VectorXd& c, const Eigen::MatrixXd& A,
                        const Eigen::VectorXd& b, const Eigen::MatrixXd& G, const Eigen::VectorXd& g_lower,
                        const Eigen::VectorXd& g_upper, const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                        Eigen::VectorXd& x) {
  Impl& p = *impl_;
  const int n = static_cast<int>(c.size());
  const int mA = static_cast<int>(A.rows()), mG = static_cast<int>(G.rows());
  auto expect = [](bool ok, const std::string& what) {
    if (!ok) throw std::invalid_argument("DenseQP::solve: " + what);
  };
  expect(H.rows() == n && H.cols() == n, "H must be n×n for c of size n = " + std::to_string(n));
  expect(A.cols() == n || mA == 0, "A must have n columns");
  expect(G.cols() == n || mG == 0, "G must have n columns");
  expect(b.size() == mA, "b must have one entry per row of A");
  expect(g_lower.size() == mG && g_upper.size() == mG, "g_lower and g_upper must have one entry per row of G");
  expect(lower.size() == n && upper.size() == n, "lower and upper must have n entries");
  p.iterations = 0, p.outer_iterations = 0;
  p.n = n, p.mA = mA, p.mG = mG, p.m = mA + mG + n;
  p.A = &A, p.G = &G;
  p.y.setZero(mA), p.z.setZero(mG), p.z_box.setZero(n);
  p.q = 0;
  x.setZero(n);
  if (!H.allFinite() || !c.allFinite() || !A.allFinite() || !b.allFinite() || !G.allFinite() ||
      g_lower.hasNaN() || g_upper.hasNaN() || lower.hasNaN() || upper.hasNaN())
    return QPStatus::NotFinite;
  if (p.warm_n != n || p.warm_mA != mA || p.warm_mG != mG) p.warm.clear();

  // the constraints: kind, sides, row norms
  const int m = p.m;
  p.kind.assign(m, kNone);
  p.lo.resize(m), p.up.resize(m), p.norm.resize(m);
  for (int k = 0; k < m; ++k) {
    double l, u, nrm;
    if (k < mA) {
      l = u = b[k], nrm = A.row(k).norm();
    } else if (k < mA + mG) {
      l = g_lower[k - mA], u = g_upper[k - mA], nrm = G.row(k - mA).norm();
    } else {
      l = lower[k - mA - mG], u = upper[k - mA - mG], nrm = 1.0;
    }
    if (l > u || l == kInf || u == -kInf) return QPStatus::Infeasible;
    p.lo[k] = l, p.up[k] = u, p.norm[k] = nrm;
    if (nrm == 0.0) {  // a zero row: 0 within its sides, or nothing can satisfy it
      if (l > p.tolerance || u < -p.tolerance) return QPStatus::Infeasible;
      continue;
    }
    if (l == u) {
      p.kind[k] = kEquality;
    } else if (std::isfinite(l) || std::isfinite(u)) {
      p.kind[k] = kInequality;
    }
  }

  p.Hreg = H;
  if (p.proximal > 0.0) p.Hreg.diagonal().array() += p.proximal;
  p.diagonal = true;  // (a diagonal H, as a projection's or a one-shot QP's, needs no factorisation)
  for (int j = 0; j < n && p.diagonal; ++j)
    for (int i = 0; i < n; ++i)
      if (i != j && p.Hreg(i, j) != 0.0) {
        p.diagonal = false;
        break;
      }
  if (p.diagonal) {
    if (!(p.Hreg.diagonal().array() > 0.0).all()) return QPStatus::NotConvex;
  } else {
    p.llt.compute(p.Hreg);
    if (p.llt.info() != Eigen::Success) return QPStatus::NotConvex;
  }
  int budget = p.max_iterations();

  QPStatus status;
  if (p.proximal == 0.0) {
    status = p.active_set(c, x, budget, true);
  } else {
    // proximal point: x ← argmin ½xᵀHx + cᵀx + ε/2‖x − x_prev‖², from x_prev = 0, each inner QP
    // warm-started from the last working set, until x stops moving
    p.x_prev.setZero(n);
    status = QPStatus::IterationLimit;
    for (int outer = 0; outer < p.max_iterations(); ++outer) {
      p.c_eff = c - p.proximal * p.x_prev;
      status = p.active_set(p.c_eff, x, budget, outer == 0);
      p.outer_iterations = outer + 1;
      if (status != QPStatus::Solved) break;
      const double moved = (x - p.x_prev).cwiseAbs().maxCoeff();
      p.x_prev = x;
      if (moved <= p.tolerance * (1.0 + x.cwiseAbs().maxCoeff())) break;
      status = QPStatus::IterationLimit;
    }
  }
  if (status == QPStatus::Solved) {
    p.multipliers();
    p.remember_working_set();
  } else {
    p.y.setZero(mA), p.z.setZero(mG), p.z_box.setZero(n);
    p.warm.clear();
  }
  return status;
}

}  // namespace ikt
