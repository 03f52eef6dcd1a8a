/*
 * Timing harness for one controller model: the arcgen step (double and float), CasADi's generated
 * C of the same law and the hand-written C, each in its own translation unit behind an adaptor
 * (bench/run.py writes the adaptors), timed in one process, interleaved, many short rounds. The clock
 * is the thread's CPU time (CLOCK_THREAD_CPUTIME_ID): on a shared machine, time the scheduler gives
 * to other processes is not counted, and the fastest round is the one least disturbed.
 *
 * Usage: harness POINTS_FILE ROUNDS STEPS
 *   POINTS_FILE: n operating points, 14 doubles each (ref[4], y[4], theta_hat[6]), n a power of two.
 * Prints one line "check NAME max_abs_dxv status_mismatches" per implementation (against the
 * double arcgen step, over all points) and one line "time NAME median min max" (ns per step over
 * the rounds) per implementation.
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime under -std=c99 */

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "points.h"

#define N_VALUES 14
#define N_OUT 13 /* xv, xv_raw, e1, z2, z3, alpha2, alpha3, theta_next[6] */
#define MAX_ROUNDS 1024

/* One controller evaluation: ref[4], y[4], theta_hat[6] in, out[13] and the status bits out. */
typedef int (*step_fn)(const void *ref, const void *y, const void *theta, void *out);

int bench_gen_double(const void *ref, const void *y, const void *theta, void *out);
int bench_gen_float(const void *ref, const void *y, const void *theta, void *out);
int bench_casadi(const void *ref, const void *y, const void *theta, void *out);
int bench_hand(const void *ref, const void *y, const void *theta, void *out);
void bench_hand_init(void);

typedef struct {
  const char *name;
  step_fn fn;
  int is_float;
} impl;

static const impl IMPLS[] = {
  {"generated", bench_gen_double, 0},
  {"generated_float", bench_gen_float, 1},
  {"casadi", bench_casadi, 0},
  {"hand", bench_hand, 0},
};
#define N_IMPLS ((int)(sizeof IMPLS / sizeof IMPLS[0]))

/* Written after every timed loop so that no result can be discarded. */
volatile double bench_sink;

static double now_ns(void)
{
  struct timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

static double out_xv(const impl *m, const void *out)
{
  return m->is_float ? (double)((const float *)out)[0] : ((const double *)out)[0];
}

static int cmp_double(const void *a, const void *b)
{
  const double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

/* ns per step of `steps` evaluations cycling through the n points (n a power of two). */
static double time_loop(const impl *m, const double *pd, const float *pf, long n, long steps)
{
  double out[N_OUT], acc = 0.0, t0, t1;
  long s;
  int status = 0;
  t0 = now_ns();
  for (s = 0; s < steps; ++s) {
    const long i = (s & (n - 1)) * N_VALUES;
    if (m->is_float)
      status += m->fn(pf + i, pf + i + 4, pf + i + 8, out);
    else
      status += m->fn(pd + i, pd + i + 4, pd + i + 8, out);
    acc += out_xv(m, out);
  }
  t1 = now_ns();
  bench_sink = acc + status;
  return (t1 - t0) / (double)steps;
}

int main(int argc, char **argv)
{
  long n, k, steps;
  int rounds, r, j;
  double *pd, *ref_xv, times[N_IMPLS][MAX_ROUNDS];
  int *ref_status;
  float *pf;

  pd = harness_points(argc, argv, N_VALUES, MAX_ROUNDS, &rounds, &steps, &n);
  if (!pd)
    return 2;
  pf = malloc((size_t)(n * N_VALUES) * sizeof *pf);
  ref_xv = malloc((size_t)n * sizeof *ref_xv);
  ref_status = malloc((size_t)n * sizeof *ref_status);
  if (!pf || !ref_xv || !ref_status) {
    fprintf(stderr, "out of memory\n");
    return 2;
  }
  for (k = 0; k < n * N_VALUES; ++k)
    pf[k] = (float)pd[k];
  bench_hand_init();

  /* Agreement with the double arcgen step on every point (this pass also warms up). */
  for (j = 0; j < N_IMPLS; ++j) {
    const impl *m = &IMPLS[j];
    double out[N_OUT], worst = 0.0;
    long bad = 0;
    for (k = 0; k < n; ++k) {
      const long i = k * N_VALUES;
      const int status = m->is_float ? m->fn(pf + i, pf + i + 4, pf + i + 8, out)
                                     : m->fn(pd + i, pd + i + 4, pd + i + 8, out);
      const double xv = out_xv(m, out);
      if (j == 0) {
        ref_xv[k] = xv;
        ref_status[k] = status;
      }
      if (fabs(xv - ref_xv[k]) > worst)
        worst = fabs(xv - ref_xv[k]);
      bad += (status & ~4) != (ref_status[k] & ~4) || (m->is_float == 0 && status != ref_status[k]);
    }
    printf("check %s %.3e %ld\n", m->name, worst, bad);
  }

  /* Interleaved rounds; the order of the implementations rotates from round to round. */
  for (r = 0; r < rounds; ++r)
    for (j = 0; j < N_IMPLS; ++j) {
      const int which = (j + r) % N_IMPLS;
      times[which][r] = time_loop(&IMPLS[which], pd, pf, n, steps);
    }
  for (j = 0; j < N_IMPLS; ++j) {
    qsort(times[j], (size_t)rounds, sizeof(double), cmp_double);
    printf("time %s %.3f %.3f %.3f\n", IMPLS[j].name, times[j][rounds / 2], times[j][0], times[j][rounds - 1]);
  }
  free(pd);
  free(pf);
  free(ref_xv);
  free(ref_status);
  return 0;
}
