/*
 * Discontinuous-projection ARC for a single-rod hydraulic actuator, written by hand.
 * Equation numbers (4)-(19) are those of Yao, Bu, Reedy, Chiu; every choice the paper leaves
 * open follows ARC_SPEC.md.  Symbols: x3 = P1/Sc3, x4 = P2/Sc3, u = xv/Sc4, PL = x3 - Ac*x4.
 *
 * Step 1 (10)-(12) writes alpha2 = bbar*x2 + Ffc(x2) + q - G(q)*z2 with
 *   q = (dx2eq - th2)/th1,   G(q) = k2s1(q)/th1min + h2(q)^2/(4*eps2*th1min),
 *   k2s1 = k2 + sum_l (c_phi2,l*gamma_l*phi2_l)^2, phi2 = [q, 1, 0, 0, 0, 0],
 *   h2 = ||thetaM||*sqrt(q^2 + 1) + delta_d.
 * Its partial derivatives (needed by (15), (16)) follow from the chain rule, with
 *   Dq = d(alpha2)/dq = 1 - z2*G'(q),
 *   z2 = x2 - dx1d + kp*(x1 - x1d),   q = (ddx1d - kp*(x2 - dx1d) - th2)/th1:
 *   d/dx1   = -kp*G
 *   d/dx2   = bbar + Ffc'(x2) - G - Dq*kp/th1
 *   d/dx1d  =  kp*G,   d/d(dx1d) = G + Dq*kp/th1,   d/d(ddx1d) = Dq/th1
 *   d/dth1  = -Dq*q/th1,   d/dth2 = -Dq/th1,   d/dth3..6 = 0.
 */
#include <math.h>

#include "hand_arc.h"

/* Clamp v to [lo, hi]; sets *hit when v is strictly outside.  NaN passes through unchanged. */
static double clamp_hit(double v, double lo, double hi, int *hit)
{
  if (v < lo) {
    *hit = 1;
    return lo;
  }
  if (v > hi) {
    *hit = 1;
    return hi;
  }
  return v;
}

void hand_arc_setup(hand_arc_params *p, const hand_arc_model *m)
{
  const double vh = (m->Vh1 * m->A2 + m->Vh2 * m->A1) / (m->A1 + m->A2); /* reference volume Vh */
  const double akq = m->kq1 * m->Sc4 * sqrt(m->Sc3);
  const double t1min = m->theta_min[0], t3min = m->theta_min[2];
  double thm2 = 0.0;
  int l;

  p->stroke_min = m->stroke_min;
  p->stroke_max = m->stroke_max;
  p->inv_Sc3 = 1.0 / m->Sc3;
  p->Sc4 = m->Sc4;

  /* (4), (5): Ac, kqc, A1bar, A2bar, bbar, scaled supply/return pressures, dp floor */
  p->Ac = m->A2 / m->A1;
  p->kqc = m->kq2 / m->kq1;
  p->A1b = m->A1 / akq;
  p->AcA2b = p->Ac * (m->A2 / akq);
  p->bbar = m->b / (m->Sc3 * m->A1);
  p->Psb = m->Ps / m->Sc3;
  p->Prb = m->Pr / m->Sc3;
  p->dpb = m->dp_min / m->Sc3;
  p->p_low = m->Pr - m->pressure_margin;
  p->p_high = m->Ps + m->pressure_margin;

  /* h1 = Vh/(Vh1 + A1*x1), h2 = Vh/(Vh2 - A2*x1) */
  p->h1a = m->Vh1 / vh;
  p->h1b = m->A1 / vh;
  p->h2a = m->Vh2 / vh;
  p->h2b = m->A2 / vh;

  /* smooth Coulomb friction Ffc(x2) = Fc/(Sc3*A1)*tanh(x2/v_c) */
  p->has_fc = m->Fc != 0.0;
  p->fc = m->Fc / (m->Sc3 * m->A1);
  p->inv_vc = 1.0 / m->v_c;
  p->fc_vc = p->fc * p->inv_vc;

  p->kp = m->kp;
  p->w2 = m->w2;
  p->w3 = m->w3;
  p->w23 = m->w2 / m->w3;
  p->inv_t1min = 1.0 / t1min;
  p->inv_t3min = 1.0 / t3min;
  p->k3 = m->k3;

  /* Robust gains (10), (16) and Theorem 1: c_phi_k,l^2 = w_k*w3/(2*c_theta3,l) */
  p->theorem = m->theorem != 0;
  p->ct3sq1 = m->c_theta3[0] * m->c_theta3[0];
  p->ct3sq2 = m->c_theta3[1] * m->c_theta3[1];
  if (p->theorem) {
    const double c21 = m->w2 * m->w3 / (2.0 * m->c_theta3[0]) * m->gamma[0] * m->gamma[0];
    const double c22 = m->w2 * m->w3 / (2.0 * m->c_theta3[1]) * m->gamma[1] * m->gamma[1];
    p->g2c = (m->k2 + c22) / t1min;
    p->g2q = c21 / t1min;
  } else {
    p->g2c = m->k2 / t1min;
    p->g2q = 0.0;
  }
  for (l = 0; l < 6; ++l) {
    const double dth = m->theta_max[l] - m->theta_min[l];
    p->c3[l] = p->theorem ? m->w3 * m->w3 / (2.0 * m->c_theta3[l]) * m->gamma[l] * m->gamma[l] : 0.0;
    thm2 += dth * dth;
    p->tsg[l] = m->Ts * m->gamma[l];
    p->adapt[l] = m->gamma[l] != 0.0;
    p->theta_init[l] = m->theta_init[l];
    p->theta_min[l] = m->theta_min[l];
    p->theta_max[l] = m->theta_max[l];
  }

  /* epsilon terms (11), (17): alpha_s2 = -h^2*z/(4*eps*theta_min) */
  p->eps2_on = m->eps2 > 0.0;
  p->eps3_on = m->eps3 > 0.0;
  p->e2k = p->eps2_on ? 1.0 / (4.0 * m->eps2 * t1min) : 0.0;
  p->e3k = p->eps3_on ? 1.0 / (4.0 * m->eps3 * t3min) : 0.0;
  p->thM2 = thm2;
  p->thM = sqrt(thm2);
  p->delta_d = m->delta_d;
  p->alpha2_q = p->eps2_on || p->g2q != 0.0;

  p->xv_max = m->xv_max;
  p->freeze = m->freeze_on_saturation != 0;
}

int hand_arc_step(const hand_arc_params *p, const double ref[4], const double y[4], double theta_hat[6],
                  double out[7])
{
  double th[6], phi3[6], tn[6];
  int tclamp = 0, l;

  /* Safety: any non-finite input -> xv = 0, theta kept (or reset), status exactly 1. */
  {
    int bad = 0;
    for (l = 0; l < 4; ++l)
      bad |= !isfinite(ref[l]) || !isfinite(y[l]);
    for (l = 0; l < 6; ++l)
      bad |= !isfinite(theta_hat[l]);
    if (bad) {
      for (l = 0; l < 6; ++l) {
        int hit = 0;
        theta_hat[l] = isfinite(theta_hat[l]) ? clamp_hit(theta_hat[l], p->theta_min[l], p->theta_max[l], &hit)
                                              : p->theta_init[l];
      }
      for (l = 0; l < 7; ++l)
        out[l] = 0.0;
      return HAND_ARC_NONFINITE_INPUT;
    }
  }

  for (l = 0; l < 6; ++l)
    th[l] = clamp_hit(theta_hat[l], p->theta_min[l], p->theta_max[l], &tclamp);

  {
    const double x1d = ref[0], dx1d = ref[1], ddx1d = ref[2], d3x1d = ref[3];
    const double x1 = y[0], x2 = y[1], x3 = y[2] * p->inv_Sc3, x4 = y[3] * p->inv_Sc3;
    const double kp = p->kp;
    const int stroke = x1 < p->stroke_min || x1 > p->stroke_max;
    /* an implausible pressure reading: the command is computed, theta_hat is held */
    const int prange = y[2] < p->p_low || y[2] > p->p_high || y[3] < p->p_low || y[3] > p->p_high;
    const double x1h = stroke ? (x1 < p->stroke_min ? p->stroke_min : p->stroke_max) : x1;
    const double r1 = 1.0 / th[0], r3 = 1.0 / th[2];
    double ffc = 0.0, dffc = 0.0;
    double e1, z2, q, gq = 0.0, g, dq, kr1, alpha2, d2, adot2c;
    double pl, s, x2hat, z3, h1, h2, aq, alpha3a, k3s1, alpha3;
    double dp1, dp2, xv_raw, xv;
    int status;

    /* Friction: tanh and its derivative from a single expm1, t = tanh(a), 1 - t^2 = 4(1+em)/(2+em)^2. */
    if (p->has_fc) {
      const double a = x2 * p->inv_vc;
      const double em = expm1(-2.0 * fabs(a));
      const double rd = 1.0 / (2.0 + em);
      const double t = -em * rd;
      ffc = p->fc * (a < 0.0 ? -t : t);
      dffc = p->fc_vc * (4.0 * (1.0 + em) * rd * rd);
    }

    /* Step 1, (10)-(12) */
    e1 = x1 - x1d;
    z2 = x2 - dx1d + kp * e1;
    q = (ddx1d - kp * (x2 - dx1d) - th[1]) * r1;
    g = p->g2c + p->g2q * q * q; /* k2s1/theta1min */
    if (p->alpha2_q) {
      gq = 2.0 * p->g2q * q; /* dk2s1/dq / theta1min */
      if (p->eps2_on) { /* (11): h2 = thM*sqrt(q^2 + 1) + delta_d */
        const double qq1 = q * q + 1.0;
        if (p->delta_d != 0.0) {
          const double n2 = sqrt(qq1);
          const double hh = p->thM * n2 + p->delta_d;
          g += hh * hh * p->e2k;
          gq += 2.0 * p->e2k * (p->thM2 * q + p->delta_d * p->thM * q / n2); /* 2*h2*h2'(q) */
        } else {
          g += p->thM2 * qq1 * p->e2k;
          gq += 2.0 * p->e2k * p->thM2 * q;
        }
      }
    }
    dq = 1.0 - z2 * gq;
    alpha2 = p->bbar * x2 + ffc + q - g * z2;

    /* partial derivatives of alpha2 (chain rule at the top of this file) */
    kr1 = dq * kp * r1;
    d2 = p->bbar + dffc - g - kr1;

    /* Step 2, (9), (14)-(15): alpha2c_dot = da2/dx1*x2 + da2/dx2*x2hat + da2/dt */
    pl = x3 - p->Ac * x4;
    s = pl - p->bbar * x2 - ffc;
    x2hat = th[0] * s + th[1];
    adot2c = g * kp * (dx1d - x2) + d2 * x2hat + (g + kr1) * ddx1d + dq * r1 * d3x1d;
    z3 = pl - alpha2;

    /* volumes at the (clamped) position */
    h1 = 1.0 / (p->h1a + p->h1b * x1h);
    h2 = 1.0 / (p->h2a - p->h2b * x1h);
    aq = p->A1b * h1 + p->AcA2b * h2;

    /* (18) entries 4-6, then (16) alpha3a */
    phi3[3] = -(h1 + p->Ac * h2) * (x3 - x4);
    phi3[4] = -h1 * (x3 - p->Prb);
    phi3[5] = p->Ac * h2 * (x4 - p->Prb);
    alpha3a = -r3 * (p->w23 * z2 * th[0] - th[2] * aq * x2 + th[3] * phi3[3] + th[4] * phi3[4] +
                     th[5] * phi3[5] - adot2c);
    phi3[0] = p->w23 * z2 - d2 * s;
    phi3[1] = -d2;
    phi3[2] = alpha3a - aq * x2;

    /* (16) robust gain k3s1 and (17) epsilon term */
    k3s1 = p->k3;
    if (p->theorem) {
      const double dth1 = -dq * q * r1, dth2 = -dq * r1; /* d(alpha2)/d(theta_hat1,2) */
      k3s1 += dth1 * dth1 * p->ct3sq1 + dth2 * dth2 * p->ct3sq2;
      for (l = 0; l < 6; ++l)
        if (p->adapt[l])
          k3s1 += p->c3[l] * phi3[l] * phi3[l];
    }
    k3s1 *= p->inv_t3min;
    if (p->eps3_on) {
      double n3 = 0.0;
      for (l = 0; l < 6; ++l)
        n3 += phi3[l] * phi3[l];
      if (p->delta_d != 0.0) {
        const double hh = p->thM * sqrt(n3) + fabs(d2) * p->delta_d;
        k3s1 += hh * hh * p->e3k;
      } else {
        k3s1 += p->thM2 * n3 * p->e3k;
      }
    }
    alpha3 = alpha3a - k3s1 * z3;

    /* Inverse of (19): branch of (5) by sign(alpha3), floor, then two square roots. */
    if (alpha3 >= 0.0) {
      dp1 = p->Psb - x3;
      dp2 = x4 - p->Prb;
    } else {
      dp1 = x3 - p->Prb;
      dp2 = p->Psb - x4;
    }
    if (dp1 < p->dpb)
      dp1 = p->dpb;
    if (dp2 < p->dpb)
      dp2 = p->dpb;
    xv_raw = p->Sc4 * alpha3 / (h1 * sqrt(dp1) + p->Ac * h2 * (p->kqc * sqrt(dp2)));

    /* Adaptation (8): tau = w2*phi2*z2 + w3*phi3*z3, Euler step, discontinuous projection */
    {
      const double w2z2 = p->w2 * z2, w3z3 = p->w3 * z3;
      const int hold = prange || (p->freeze && fabs(xv_raw) > p->xv_max);
      int fin = isfinite(xv_raw) && isfinite(e1) && isfinite(z2) && isfinite(z3) && isfinite(alpha2) &&
                isfinite(alpha3);
      for (l = 0; l < 6; ++l) {
        if (p->adapt[l]) {
          double tau = w3z3 * phi3[l];
          int hit = 0;
          if (l == 0)
            tau += w2z2 * q;
          else if (l == 1)
            tau += w2z2;
          {
            const double upd = th[l] + p->tsg[l] * tau;
            fin = fin && isfinite(upd);
            tn[l] = hold ? th[l] : clamp_hit(upd, p->theta_min[l], p->theta_max[l], &hit);
          }
        } else {
          tn[l] = th[l];
        }
      }
      status = (stroke ? HAND_ARC_STROKE_CLAMP : 0) | (tclamp ? HAND_ARC_THETA_CLAMPED : 0) |
               (prange ? HAND_ARC_PRESSURE_RANGE : 0);
      if (!fin) {
        for (l = 0; l < 6; ++l)
          theta_hat[l] = th[l];
        for (l = 0; l < 7; ++l)
          out[l] = 0.0;
        return status | HAND_ARC_NUMERIC_FAULT;
      }
    }

    xv = xv_raw;
    if (xv > p->xv_max) {
      xv = p->xv_max;
      status |= HAND_ARC_XV_SATURATED;
    } else if (xv < -p->xv_max) {
      xv = -p->xv_max;
      status |= HAND_ARC_XV_SATURATED;
    }
    for (l = 0; l < 6; ++l)
      theta_hat[l] = tn[l];
    out[0] = xv;
    out[1] = xv_raw;
    out[2] = e1;
    out[3] = z2;
    out[4] = z3;
    out[5] = alpha2;
    out[6] = alpha3;
    return status;
  }
}
