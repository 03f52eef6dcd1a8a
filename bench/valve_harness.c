/*
 * Timing harness for the valve step against the paper's law: the generated double C step of the
 * paper's law (swing_arm), of the first-order valve step (valve_arm) and of the second-order valve
 * step (valve_arm2), each step its own translation unit (bench/run.py builds and compiles them), timed
 * in one process, interleaved, many short rounds, on the thread's CPU time (CLOCK_THREAD_CPUTIME_ID),
 * as bench/harness.c times the other implementations.
 *
 * Each law keeps one controller state for the whole run, as a real loop does: theta_hat (and the
 * valve steps' spool estimate xv_hat) come out of one step and go into the next; only the reference
 * and the measurement come from the fixed array of operating points.
 *
 * Usage: valve_harness POINTS_FILE ROUNDS STEPS
 *   POINTS_FILE: n operating points, 10 doubles each (ref[6], y[4]), n a power of two; the paper's
 *   step reads ref[0..3], the first-order valve step ref[0..4], the second-order one ref[0..5].
 * Prints one line "check NAME saturated theta_clamped pressure_range fault" per law (the share of the
 * steps of an untimed pass over 4n steps with each status bit set; the pass also warms up) and one line
 * "time NAME median min max" (ns per step over the rounds) per law.
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime under -std=c99 */

#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "points.h"
#include "swing_arm.h"
#include "valve_arm.h"
#include "valve_arm2.h"

#define N_VALUES 10 /* ref[6], y[4] */
#define MAX_ROUNDS 1024
#define N_LAWS 3

/* Written after every timed loop so that no result can be discarded. */
volatile double bench_sink;

static swing_arm_state paper_state;
static valve_arm_state valve1_state;
static valve_arm2_state valve2_state;

static double now_ns(void)
{
  struct timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

static int cmp_double(const void *a, const void *b)
{
  const double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

/* `steps` steps of one law cycling through the n points (n a power of two), its state carried from
 * step to step; returns the OR of the status bits, and the count of steps with each bit in counts. */
#define LAW_LOOP(fname, law, state)                                                        \
  static int fname(const double *p, long n, long steps, long counts[6])                   \
  {                                                                                        \
    law##_real xv;                                                                         \
    law##_diag d;                                                                          \
    double acc = 0.0;                                                                      \
    long s;                                                                                \
    int bits = 0, b;                                                                       \
    for (s = 0; s < steps; ++s) {                                                          \
      const long i = (s & (n - 1)) * N_VALUES;                                             \
      const int status = law##_step(&state, p + i, p + i + 6, &xv, &d);                    \
      bits |= status;                                                                      \
      acc += xv;                                                                           \
      if (counts)                                                                          \
        for (b = 0; b < 6; ++b)                                                            \
          counts[b] += (status >> b) & 1;                                                  \
    }                                                                                      \
    bench_sink = acc;                                                                      \
    return bits;                                                                           \
  }

LAW_LOOP(paper_loop, swing_arm, paper_state)
LAW_LOOP(valve1_loop, valve_arm, valve1_state)
LAW_LOOP(valve2_loop, valve_arm2, valve2_state)

typedef int (*loop_fn)(const double *p, long n, long steps, long counts[6]);

static const struct {
  const char *name;
  loop_fn loop;
} LAWS[N_LAWS] = {
  {"paper", paper_loop},
  {"valve_step", valve1_loop},
  {"valve_step_order2", valve2_loop},
};

static double time_loop(int law, const double *p, long n, long steps)
{
  double t0, t1;
  int bits;
  t0 = now_ns();
  bits = LAWS[law].loop(p, n, steps, NULL);
  t1 = now_ns();
  bench_sink += bits;
  return (t1 - t0) / (double)steps;
}

int main(int argc, char **argv)
{
  static double times[N_LAWS][MAX_ROUNDS];
  long n, steps;
  int rounds, r, j;
  double *points;

  points = harness_points(argc, argv, N_VALUES, MAX_ROUNDS, &rounds, &steps, &n);
  if (!points)
    return 2;
  swing_arm_init(&paper_state);
  valve_arm_init(&valve1_state);
  valve_arm2_init(&valve2_state);

  /* The status bits of each law over an untimed pass (which also warms up); the state carries on. */
  for (j = 0; j < N_LAWS; ++j) {
    long counts[6] = {0, 0, 0, 0, 0, 0};
    const long pass = 4 * n;
    LAWS[j].loop(points, n, pass, counts);
    printf("check %s %.4f %.4f %.4f %.4f\n", LAWS[j].name, (double)counts[2] / (double)pass,
           (double)counts[3] / (double)pass, (double)counts[5] / (double)pass,
           (double)(counts[0] + counts[4]) / (double)pass);
  }

  /* Interleaved rounds; the order of the laws rotates from round to round. */
  for (r = 0; r < rounds; ++r)
    for (j = 0; j < N_LAWS; ++j) {
      const int which = (j + r) % N_LAWS;
      times[which][r] = time_loop(which, points, n, steps);
    }
  for (j = 0; j < N_LAWS; ++j) {
    qsort(times[j], (size_t)rounds, sizeof(double), cmp_double);
    printf("time %s %.3f %.3f %.3f\n", LAWS[j].name, times[j][rounds / 2], times[j][0], times[j][rounds - 1]);
  }
  free(points);
  return 0;
}
