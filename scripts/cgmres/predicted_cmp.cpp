// Side-by-side harness, C++ side, predicted-field problem: CGMRES SingleShootingCGMRESSolver
// (the peer's headers, ../shared/baselines/cgmres/include) on ocp_detumble_predicted.hpp
// (x = [w; B], 6 states) with the flight core's default settings: T(t) = 22 (1 - exp(-0.5 t)),
// zeta = 10, forward differences with h = 1e-6 (the peer's method), dt = 0.1, f64.
//   predicted_cmp fdcheck                     the OCP's derivatives against finite differences
//   predicted_cmp equiv N K traj.txt out.txt  per update: ||F|| m_x v rho (U[0] after it), then U
//   predicted_cmp time traj.txt reps [configs] per-update times, RESULT lines
// The same CLI and output as the peer's cgmres_cmp. traj.txt (cgmres_side pred dump): line 1
// "mx v rho" (the initial U, every horizon step), then "t wx wy wz bx by bz" per sample;
// sample 0 is the initial solve (not run here); the state of a sample is [w; b].
#include "ocp_detumble_predicted.hpp"
#include "cgmres/single_shooting_cgmres_solver.hpp"
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

using OCP = cgmres::OCP_detumble_predicted;
constexpr double TF = 22.0, ALPHA = 0.5;  // MpcSettings::default(): tf_s, alpha

struct Sample { double t, x[6]; };
static double init_uc[3];
static std::vector<Sample> traj;

static void load(const char* path) {
  FILE* f = std::fopen(path, "r");
  if (!f) { std::perror(path); std::exit(2); }
  if (std::fscanf(f, "%lf %lf %lf", &init_uc[0], &init_uc[1], &init_uc[2]) != 3) std::exit(2);
  Sample s;
  while (std::fscanf(f, "%lf %lf %lf %lf %lf %lf %lf", &s.t, &s.x[0], &s.x[1], &s.x[2], &s.x[3], &s.x[4], &s.x[5]) == 7)
    traj.push_back(s);
  std::fclose(f);
  if (traj.size() < 2) { std::fprintf(stderr, "%s: fewer than 2 samples\n", path); std::exit(2); }
}

static cgmres::SolverSettings settings() {
  cgmres::SolverSettings s;
  s.finite_difference_epsilon = 1.0e-6;  // MpcSettings::h
  s.sampling_time = 0.1;                 // MpcSettings::dt_s, the 10 Hz trajectory
  s.zeta = 10.0;                         // MpcSettings::zeta
  s.verbose_level = 0;
  s.profile_solver = false;              // no timer inside update()
  return s;
}

template <int N, int K>
struct Run {
  using Solver = cgmres::SingleShootingCGMRESSolver<OCP, N, K>;
  OCP ocp;
  Solver* mpc = nullptr;
  Run() { reset(); }
  ~Run() { delete mpc; }
  void reset() {
    delete mpc;
    mpc = new Solver(ocp, cgmres::Horizon(TF, ALPHA), settings());
    cgmres::Vector<3> uc; uc << init_uc[0], init_uc[1], init_uc[2];
    mpc->set_uc(uc);  // U = [init; N], U' = 0
  }
  inline void step(const Sample& s) {
    cgmres::Vector<6> x;
    x << s.x[0], s.x[1], s.x[2], s.x[3], s.x[4], s.x[5];
    mpc->update(s.t - traj[0].t, x);
  }
};

template <int N, int K>
static void equiv(const char* out) {
  Run<N, K> r;
  FILE* f = std::fopen(out, "w");
  if (!f) { std::perror(out); std::exit(2); }
  for (size_t i = 1; i < traj.size(); ++i) {
    r.step(traj[i]);
    const auto& u = r.mpc->ucopt()[0];
    std::fprintf(f, "%.17g %.17g %.17g %.17g\n", r.mpc->optError(), u[0], u[1], u[2]);
  }
  std::fprintf(f, "U");
  for (int i = 0; i < N; ++i) for (int k = 0; k < 3; ++k) std::fprintf(f, " %.17g", r.mpc->ucopt()[i][k]);
  std::fprintf(f, "\n");
  std::fclose(f);
}

static double pct(const std::vector<double>& s, double q) {
  size_t i = (size_t)std::ceil(q * s.size());
  i = std::min(std::max<size_t>(i, 1), s.size()) - 1;
  return s[i];
}

template <int N, int K>
static void timeit(int reps) {
  Run<N, K> r;
  const size_t n = traj.size() - 1;
  std::vector<double> best(n, 1e300), pooled, t(n), repmed;
  double sink = 0;
  for (int rep = 0; rep < reps; ++rep) {
    r.reset();
    for (size_t i = 0; i < n; ++i) {
      auto t0 = std::chrono::steady_clock::now();
      r.step(traj[i + 1]);
      auto t1 = std::chrono::steady_clock::now();
      t[i] = std::chrono::duration<double, std::micro>(t1 - t0).count();
      sink += r.mpc->uopt()[0][0];
    }
    for (size_t i = 0; i < n; ++i) best[i] = std::min(best[i], t[i]);
    pooled.insert(pooled.end(), t.begin(), t.end());
    std::vector<double> s = t; std::sort(s.begin(), s.end()); repmed.push_back(pct(s, 0.5));
  }
  std::sort(best.begin(), best.end()); std::sort(pooled.begin(), pooled.end());
  std::printf("RESULT cpp n%d.k%d best_median %.4f best_p99 %.4f pooled_median %.4f pooled_p99 %.4f rep_median_min %.4f rep_median_max %.4f steps %zu reps %d sink %.6g\n",
              N, K, pct(best, .5), pct(best, .99), pct(pooled, .5), pct(pooled, .99),
              *std::min_element(repmed.begin(), repmed.end()), *std::max_element(repmed.begin(), repmed.end()), n, reps, sink);
  std::fflush(stdout);
}

// fdcheck: every hand-derived derivative of the OCP against central differences of H = L +
// l.f + rho C and phi, at a state of the trajectory's magnitudes. H and phi are polynomials of
// degree <= 2 in each single coordinate (w, B, l, m_x, v, rho), so a central difference along
// one coordinate has no truncation error at any step: the steps are large (1e-2 of w, u;
// 1e-5 of B ~ the field; 1 of l) and the difference is rounding only (~1e-10 relative).
// The model f itself is checked against independent forms: w' against J^-1 ((m x B) - w x
// (J w)) written out with vectors, B' against the central difference of the body-frame field
// of a body rotating at w (Rodrigues: B(s) = B rotated by -|w| s about w; truncation
// O((|w| s)^2) ~ 1e-8), and f against dH/dl.
static int fdcheck() {
  OCP o;
  const double x[6] = {0.07, -0.05, 0.11, 1.3e-5, -2.1e-5, 3.2e-5};
  const double u[3] = {3.0, 9.5, 5e-3};
  const double l[6] = {0.8, -1.7, 2.3, 40.0, -25.0, 60.0};
  double worst = 0;
  auto report = [&](const char* what, int k, double an, double fd) {
    const double rel = std::abs(fd - an) / std::max(1e-12, std::abs(an));
    std::printf("%s[%d] analytic %.12g  reference %.12g  rel %.1e\n", what, k, an, fd, rel);
    worst = std::max(worst, rel);
  };
  // hx = dH/dx, phix = dphi/dx
  double hx[6], phix[6];
  o.eval_hx(0, x, u, l, hx); o.eval_phix(0, x, phix);
  for (int k = 0; k < 6; ++k) {
    const double e = k < 3 ? 1e-2 : 1e-5;
    double xp[6], xm[6];
    std::memcpy(xp, x, sizeof x); std::memcpy(xm, x, sizeof x); xp[k] += e; xm[k] -= e;
    report("hx", k, hx[k], (o.eval_H(xp, u, l) - o.eval_H(xm, u, l)) / (2 * e));
    const double pfd = (o.eval_phi(xp) - o.eval_phi(xm)) / (2 * e);
    // phix[3..6] = 0 exactly: check the difference is 0 too (absolute)
    if (k < 3) report("phix", k, phix[k], pfd);
    else { std::printf("phix[%d] analytic %.12g  reference %.12g\n", k, phix[k], pfd); worst = std::max(worst, std::abs(pfd - phix[k])); }
  }
  // hu = dH/du
  double hu[3]; o.eval_hu(0, x, u, l, hu);
  for (int k = 0; k < 3; ++k) {
    const double e = 1e-2;
    double up[3], um[3];
    std::memcpy(up, u, sizeof u); std::memcpy(um, u, sizeof u); up[k] += e; um[k] -= e;
    report("hu", k, hu[k], (o.eval_H(x, up, l) - o.eval_H(x, um, l)) / (2 * e));
  }
  // f = dH/dl
  double f[6]; o.eval_f(0, x, u, f);
  for (int k = 0; k < 6; ++k) {
    const double e = 1.0;
    double lp[6], lm[6];
    std::memcpy(lp, l, sizeof l); std::memcpy(lm, l, sizeof l); lp[k] += e; lm[k] -= e;
    report("f=dH/dl", k, f[k], (o.eval_H(x, u, lp) - o.eval_H(x, u, lm)) / (2 * e));
  }
  // w' = J^-1 ((m x B) - w x (J w)), m = [m_x, 0, 0]
  {
    const double J[3] = {o.Jx, o.Jy, o.Jz}, w[3] = {x[0], x[1], x[2]}, B[3] = {x[3], x[4], x[5]};
    const double m[3] = {u[0], 0.0, 0.0}, Jw[3] = {J[0] * w[0], J[1] * w[1], J[2] * w[2]};
    auto cross = [](const double* a, const double* b, double* c) {
      c[0] = a[1] * b[2] - a[2] * b[1]; c[1] = a[2] * b[0] - a[0] * b[2]; c[2] = a[0] * b[1] - a[1] * b[0];
    };
    double mB[3], wJw[3];
    cross(m, B, mB); cross(w, Jw, wJw);
    for (int k = 0; k < 3; ++k) report("f(w) vs Euler", k, f[k], (mB[k] - wJw[k]) / J[k]);
    // B(s): rotation of B by angle -|w| s about n = w / |w|
    const double wn = std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    const double n[3] = {w[0] / wn, w[1] / wn, w[2] / wn};
    auto rot = [&](double s, double* out) {
      const double th = -wn * s, c = std::cos(th), sn = std::sin(th);
      double nB[3]; cross(n, B, nB);
      const double nd = n[0] * B[0] + n[1] * B[1] + n[2] * B[2];
      for (int k = 0; k < 3; ++k) out[k] = B[k] * c + nB[k] * sn + n[k] * nd * (1 - c);
    };
    const double s = 1e-3;
    double bp[3], bm[3];
    rot(s, bp); rot(-s, bm);
    for (int k = 0; k < 3; ++k) report("f(B) vs rotating field", k, f[3 + k], (bp[k] - bm[k]) / (2 * s));
  }
  std::printf("max relative difference %.3g\n", worst);
  // Bound: ~300x the rotation's truncation (3e-9 measured), ~1e4x the differences' rounding.
  if (worst > 1e-6) { std::printf("fdcheck FAILED\n"); return 1; }
  std::printf("fdcheck ok\n");
  return 0;
}

#define CONFIGS(X) X(10, 5) X(10, 10) X(20, 5) X(20, 10) X(50, 5) X(50, 10)

int main(int argc, char** argv) {
  if (argc >= 2 && !std::strcmp(argv[1], "fdcheck")) return fdcheck();
  if (argc >= 6 && !std::strcmp(argv[1], "equiv")) {
    load(argv[4]);
    int N = std::atoi(argv[2]), K = std::atoi(argv[3]);
#define EQ(n, k) if (N == n && K == k) { equiv<n, k>(argv[5]); return 0; }
    CONFIGS(EQ)
    std::fprintf(stderr, "equiv: no configuration n%d.k%d\n", N, K);
    return 3;
  }
  if (argc >= 4 && !std::strcmp(argv[1], "time")) {
    load(argv[2]);
    int reps = std::atoi(argv[3]);
    std::string only = argc >= 5 ? argv[4] : "";
#define TM(n, k) if (only.empty() || only.find("n" #n ".k" #k ",") != std::string::npos) timeit<n, k>(reps);
    CONFIGS(TM)
    return 0;
  }
  std::fprintf(stderr, "usage: predicted_cmp fdcheck | equiv N K TRAJ OUT | time TRAJ REPS [n20.k10,...]\n");
  return 2;
}
