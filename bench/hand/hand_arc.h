/*
 * Hand-written reference implementation of the discontinuous-projection ARC law for a
 * single-rod hydraulic actuator (Yao, Bu, Reedy, Chiu), exactly as pinned in ARC_SPEC.md.
 *
 * C99, libm only, no dynamic memory, no global state, reentrant.  All model constants are
 * folded once by hand_arc_setup(); hand_arc_step() is one controller evaluation.
 */
#ifndef HAND_ARC_H
#define HAND_ARC_H

#ifdef __cplusplus
extern "C" {
#endif

/* Status bits returned by hand_arc_step(). */
#define HAND_ARC_NONFINITE_INPUT 1  /* some of ref, y, theta_hat is NaN/Inf          */
#define HAND_ARC_STROKE_CLAMP    2  /* x1 outside [stroke_min, stroke_max] (strict)  */
#define HAND_ARC_XV_SATURATED    4  /* |xv_raw| > xv_max (strict)                    */
#define HAND_ARC_THETA_CLAMPED   8  /* some theta_hat_i outside its bounds (strict)  */
#define HAND_ARC_NUMERIC_FAULT  16  /* finite inputs but a non-finite result         */
#define HAND_ARC_PRESSURE_RANGE 32  /* P1 or P2 outside [Pr - margin, Ps + margin]: theta held */

/* The model, SI units (m, m^2, m^3, Pa, kg, s, V; kq in m^3/(s*V*sqrt(Pa))). */
typedef struct {
  double A1, A2, Vh1, Vh2, kq1, kq2, beta_e, Ps, Pr, m, b, Fc, Ctm, Cem1, Cem2, stroke_min, stroke_max;
  double Sc3, Sc4;
  double Ts, kp, k2, k3, w2, w3;
  int theorem;              /* 0: gain_form constant, 1: gain_form theorem */
  double eps2, eps3;        /* <= 0 means "absent": that robust term is 0 */
  double delta_d, c_theta3[6], v_c, dp_min, xv_max;
  double pressure_margin;   /* a measured pressure outside [Pr - margin, Ps + margin] is implausible */
  int freeze_on_saturation; /* 1: theta held while |xv_raw| > xv_max (beyond the paper) */
  double theta_init[6], theta_min[6], theta_max[6], gamma[6];
} hand_arc_model;

/* Per-model constants folded once by hand_arc_setup(). */
typedef struct {
  /* plant / scaling (eqs. 4-6) */
  double stroke_min, stroke_max;
  double inv_Sc3, Sc4;
  double Ac, kqc, A1b, AcA2b, bbar, Psb, Prb, dpb; /* Ac, kqc, A1bar, Ac*A2bar, bbar, Ps/Sc3, Pr/Sc3, dp_min/Sc3 */
  double p_low, p_high;                            /* Pr - pressure_margin, Ps + pressure_margin [Pa] */
  double h1a, h1b, h2a, h2b;                       /* h1 = 1/(h1a + h1b*x1), h2 = 1/(h2a - h2b*x1) */
  int has_fc;
  double fc, inv_vc, fc_vc;                        /* Fc/(Sc3*A1), 1/v_c, Fc/(Sc3*A1*v_c) */
  /* gains (eqs. 10-18) */
  double kp, w2, w3, w23;                          /* w23 = w2/w3 */
  double inv_t1min, inv_t3min;
  double g2c;                                      /* constant part of k2s1/theta1min */
  double g2q;                                      /* k2s1/theta1min = g2c + g2q*q^2 (theorem, gamma1 > 0) */
  int theorem, eps2_on, eps3_on, alpha2_q;          /* alpha2_q: alpha2's gain depends on q */
  double k3;
  double ct3sq1, ct3sq2;                           /* c_theta3,l^2, l = 1, 2 */
  double c3[6];                                    /* (c_phi3,l * gamma_l)^2 */
  double e2k, e3k;                                 /* 1/(4*eps2*theta1min), 1/(4*eps3*theta3min) */
  double thM, thM2, delta_d;                       /* ||theta_max - theta_min||, its square, delta_d */
  /* valve and adaptation (eqs. 8, 19) */
  double xv_max;
  double tsg[6];                                   /* Ts * gamma_l */
  int freeze;                                      /* hold theta while the command saturates */
  int adapt[6];                                    /* gamma_l > 0 */
  double theta_init[6], theta_min[6], theta_max[6];
} hand_arc_params;

void hand_arc_setup(hand_arc_params *p, const hand_arc_model *m);

/* ref = {x1d, dx1d, ddx1d, dddx1d}, y = {x1, x2, P1, P2} (SI).
 * theta_hat: in = theta_hat for this step, out = theta_hat for the next step.
 * out = {xv, xv_raw, e1, z2, z3, alpha2, alpha3}.  Returns the status bits above. */
int hand_arc_step(const hand_arc_params *p, const double ref[4], const double y[4], double theta_hat[6],
                  double out[7]);

#ifdef __cplusplus
}
#endif

#endif /* HAND_ARC_H */
