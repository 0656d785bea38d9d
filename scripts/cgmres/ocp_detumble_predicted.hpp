// The flight core's default MPC problem (flight/core/src/mpc/problem.rs with
// FieldModel::Predict, MpcSettings::default(), weight condition 1) as an OCP for the CGMRES
// headers (S. Katayama, MIT; ../shared/baselines/cgmres/include), written for this project
// (the peer's own ocp_detumble.hpp is the held-field, 3-state problem).
//
//   x = [w; B] (6 states: body rate, body field), u = [m_x, v], multiplier rho of
//   C = m_x^2 + v^2 - m_max^2 = 0
//   w' = J^-1 ((m x B) - w x (J w)), m = [m_x, 0, 0]:
//        w0' = a0 w1 w2, w1' = a1 w2 w0 - B_z m_x / Jy, w2' = a2 w0 w1 + B_y m_x / Jz,
//        a = [(Jy - Jz)/Jx, (Jz - Jx)/Jy, (Jx - Jy)/Jz]
//   B' = -w x B = B x w (an inertially fixed field seen from the rotating body)
//   L = 1/2 (q0 w0^2 + q1 w1^2 + q2 w2^2) + 1/2 r1 m_x^2 - r2 v, phi = 1/2 |w|^2
//   (the field is not weighted: phi_B = 0, L_B = 0)
//
// Hand-derived derivatives, with l = [l_w; l_B] (predicted_cmp fdcheck checks them against
// central finite differences of H = L + l.f + rho C and phi):
//   H_w = Q w + [l1 a1 w2 + l2 a2 w1, l0 a0 w2 + l2 a2 w0, l0 a0 w1 + l1 a1 w0] + l_B x B
//         (d/dw of l_B.(B x w) = d/dw of w.(l_B x B))
//   H_B = w x l_B + [0, l2 m_x / Jz, -l1 m_x / Jy]
//         (d/dB of l_B.(B x w) = d/dB of B.(w x l_B); the torque terms of l_w.w')
//   H_u = [r1 m_x + 2 rho m_x + (-l1 B_z / Jy + l2 B_y / Jz), -r2 + 2 rho v, C]
//   phi_x = [w; 0]
// Every expression is written in the operation order of problem.rs (f, hx, hu_c,
// terminal_costate), so that without FMA contraction (-ffp-contract=off) F(U) of the
// SingleShootingNLP is the flight core's f64 residual_predicted to the last bit (the
// horizon's exp is glibc's here, libm's there: at most an ulp of dtau).
#ifndef CGMRES_OCP_DETUMBLE_PREDICTED_HPP_
#define CGMRES_OCP_DETUMBLE_PREDICTED_HPP_
#include <array>
#include <cmath>
#include <iostream>
#include "cgmres/types.hpp"

namespace cgmres {
class OCP_detumble_predicted {
public:
  static constexpr int nx = 6;
  static constexpr int nu = 2;
  static constexpr int nc = 1;
  static constexpr int nh = 0;
  static constexpr int nuc = nu + nc;
  static constexpr int nub = 0;
  static constexpr std::array<int, 0> ubound_indices = {};
  std::array<double, 0> umin = {};
  std::array<double, 0> umax = {};
  std::array<double, 0> dummy_weight = {};

  // MpcSettings::default(): inertia, q1 (condition 1), r1, r2, m_max.
  double Jx = 0.0045870, Jy = 0.031420, Jz = 0.031249;
  double a0 = (Jy - Jz) / Jx, a1 = (Jz - Jx) / Jy, a2 = (Jx - Jy) / Jz;
  std::array<double, 3> q = {std::pow(10.0, 3.5), 1.0e-2, 1.0e-2};
  double r1 = 1.0e-2, r2 = 0.1, m_max = 10.0;

  // The field is part of the state: nothing to copy in per update.
  void synchronize() {}
  void disp(std::ostream& os) const { os << "OCP_detumble_predicted (x = [w; B], B' = -w x B)" << std::endl; }
  friend std::ostream& operator<<(std::ostream& os, const OCP_detumble_predicted& o) { o.disp(os); return os; }

  void eval_f(const double, const double* x, const double* u, double* dx) const {
    const double w0 = x[0], w1 = x[1], w2 = x[2], b0 = x[3], b1 = x[4], b2 = x[5];
    const double mx = u[0];
    dx[0] = a0 * w1 * w2;
    dx[1] = a1 * w2 * w0 - b2 * mx / Jy;
    dx[2] = a2 * w0 * w1 + b1 * mx / Jz;
    // B x w
    dx[3] = b1 * w2 - b2 * w1;
    dx[4] = b2 * w0 - b0 * w2;
    dx[5] = b0 * w1 - b1 * w0;
  }
  void eval_phix(const double, const double* x, double* phix) const {
    phix[0] = x[0]; phix[1] = x[1]; phix[2] = x[2];
    phix[3] = 0.0; phix[4] = 0.0; phix[5] = 0.0;
  }
  void eval_hx(const double, const double* x, const double* u, const double* l, double* hx) const {
    const double w0 = x[0], w1 = x[1], w2 = x[2], b0 = x[3], b1 = x[4], b2 = x[5];
    const double l3 = l[3], l4 = l[4], l5 = l[5];
    const double mx = u[0];
    // Q w + (the rate terms), then + l_B x B
    hx[0] = q[0] * w0 + l[1] * a1 * w2 + l[2] * a2 * w1;
    hx[1] = q[1] * w1 + l[0] * a0 * w2 + l[2] * a2 * w0;
    hx[2] = q[2] * w2 + l[0] * a0 * w1 + l[1] * a1 * w0;
    hx[0] += l4 * b2 - l5 * b1;
    hx[1] += l5 * b0 - l3 * b2;
    hx[2] += l3 * b1 - l4 * b0;
    // w x l_B, then the torque terms
    hx[3] = w1 * l5 - w2 * l4;
    hx[4] = w2 * l3 - w0 * l5;
    hx[5] = w0 * l4 - w1 * l3;
    hx[4] += l[2] * mx / Jz;
    hx[5] -= l[1] * mx / Jy;
  }
  void eval_hu(const double, const double* x, const double* u, const double* l, double* hu) const {
    const double mx = u[0], v = u[1], rho = u[2];
    const double gain = -l[1] * x[5] / Jy + l[2] * x[4] / Jz;
    hu[0] = r1 * mx + 2.0 * rho * mx + gain;
    hu[1] = -r2 + 2.0 * rho * v;
    hu[2] = mx * mx + v * v - m_max * m_max;
  }

  // For predicted_cmp fdcheck: H = L + l.f + rho C and the terminal cost phi.
  double eval_H(const double* x, const double* u, const double* l) const {
    double dx[6]; eval_f(0, x, u, dx);
    const double mx = u[0], v = u[1], rho = u[2];
    double h = 0.5 * (q[0] * x[0] * x[0] + q[1] * x[1] * x[1] + q[2] * x[2] * x[2])
             + 0.5 * r1 * mx * mx - r2 * v + rho * (mx * mx + v * v - m_max * m_max);
    for (int k = 0; k < 6; ++k) h += l[k] * dx[k];
    return h;
  }
  double eval_phi(const double* x) const {
    return 0.5 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
  }
};
}  // namespace cgmres
#endif
