/*
 * daq_main.c: the generated adaptive robust controller in a fixed-rate data-acquisition loop.
 *
 * Every sample period Ts (from the model file, via build/daq_config.h):
 *   sleep until the absolute deadline (clock_nanosleep on CLOCK_MONOTONIC, TIMER_ABSTIME),
 *   read the position and the two pressures, estimate the velocity with the generated
 *   <name>_velocity step (the estimate the controller's loop check and design assume), evaluate the
 *   reference, run one controller step, write the valve.
 * The deadlines are k*Ts after the start, so timing errors do not accumulate. A period whose
 * work finishes after the next deadline is an overrun; it is counted, and the loop carries on
 * with the next deadline (which has then already passed, so that period starts at once).
 *
 * Usage: daq [--seconds S] [--seed N] [--rt]
 *   --seconds S  run time [s] (default 10)
 *   --seed N     seed of the simulated sensor noise (default 1)
 *   --rt         lock memory and run under SCHED_FIFO (needs the privilege; a warning otherwise)
 * A progress line per second goes to stderr; the last line on stdout is one JSON object:
 *   {"steps", "step_ns_mean", "step_ns_p99", "step_ns_max", "overruns", "max_abs_error_m"}
 * Exit status: 0, 1 on a hardware or controller fault, 2 on bad arguments.
 */
#include <errno.h>
#include <math.h>
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

#include "daq_config.h"
#include "hal.h"
#include DAQ_CONTROLLER_HEADER /* the model's step, from daq_config.h */
#include DAQ_VELOCITY_HEADER   /* the model's velocity estimate */
#include "trajectory.h"

#define NS_PER_S 1000000000LL

/* The slow point-to-point move of ARC_SPEC section 4: -0.1 m to +0.1 m and back, 10 s a pass. */
static const double MOVE_POSITIONS[] = { -0.1, 0.1, -0.1 };  /* [m] */
#define MOVE_VMAX 0.1                                        /* [m/s] */
#define MOVE_AMAX 0.2                                        /* [m/s^2] */
#define MOVE_JMAX (10.0 * MOVE_AMAX)                         /* [m/s^3] */
#define MOVE_DWELL 2.4                                       /* [s] at rest between moves */
/* A controller that takes x1d^(4) (and x1d^(5)), the valve step, gets the moves averaged over this
 * window once (twice): snap- (crackle-) limited, as arcgen.sim.experiments.SNAP_RISE makes them. */
#define MOVE_SNAP_RISE 0.01                                  /* [s] */

static long long to_ns(const struct timespec *t)
{
    return (long long)t->tv_sec * NS_PER_S + t->tv_nsec;
}

static struct timespec from_ns(long long ns)
{
    struct timespec t;
    t.tv_sec = (time_t)(ns / NS_PER_S);
    t.tv_nsec = (long)(ns % NS_PER_S);
    return t;
}

static long long now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return to_ns(&t);
}

/* Sleep until the absolute time deadline_ns on CLOCK_MONOTONIC (returns at once if it has passed). */
static void sleep_until(long long deadline_ns)
{
    const struct timespec deadline = from_ns(deadline_ns);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &deadline, NULL) == EINTR) {
        /* interrupted by a signal: sleep again */
    }
}

static int compare_ns(const void *a, const void *b)
{
    const long long x = *(const long long *)a, y = *(const long long *)b;
    return (x > y) - (x < y);
}

/* Lock memory and ask for real-time scheduling; warnings only, the loop runs either way. */
static void go_real_time(void)
{
    struct sched_param param;
    if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
        fprintf(stderr, "daq: warning: mlockall failed (%s)\n", strerror(errno));
    }
    memset(&param, 0, sizeof param);
    param.sched_priority = 80;
    if (sched_setscheduler(0, SCHED_FIFO, &param) != 0) {
        fprintf(stderr, "daq: warning: SCHED_FIFO not available (%s)\n", strerror(errno));
    }
}

static int parse_args(int argc, char **argv, double *seconds, unsigned long *seed, int *rt)
{
    int i;
    for (i = 1; i < argc; ++i) {
        char *end = NULL;
        if (strcmp(argv[i], "--seconds") == 0 && i + 1 < argc) {
            *seconds = strtod(argv[++i], &end);
            if (*end != '\0' || !(*seconds > 0.0) || *seconds > 1.0e6) {
                fprintf(stderr, "daq: --seconds needs a positive number of seconds\n");
                return -1;
            }
        } else if (strcmp(argv[i], "--seed") == 0 && i + 1 < argc) {
            *seed = strtoul(argv[++i], &end, 10);
            if (*end != '\0') {
                fprintf(stderr, "daq: --seed needs a non-negative integer\n");
                return -1;
            }
        } else if (strcmp(argv[i], "--rt") == 0) {
            *rt = 1;
        } else {
            fprintf(stderr, "usage: %s [--seconds S] [--seed N] [--rt]\n", argv[0]);
            return -1;
        }
    }
    return 0;
}

int main(int argc, char **argv)
{
    const double ts = DAQ_TS_S;
    const long long period_ns = llround(ts * 1e9);
    double seconds = 10.0;
    unsigned long seed = 1;
    int rt = 0;
    const long report_every = ts < 1.0 ? (long)llround(1.0 / ts) : 1; /* steps per progress line */
    long steps, k, overruns = 0, saturated = 0;
    long long *step_ns, start_ns, deadline_ns, sum_ns = 0, late_max_ns = 0, second_max_ns = 0;
    double max_abs_error = 0.0, second_error = 0.0;
    int status_seen = 0, failed = 0;
    trajectory move;
    daq_state controller;
    daq_velocity_state velocity;
    hal_config config;
    hal *h;

    if (parse_args(argc, argv, &seconds, &seed, &rt) != 0) {
        return 2;
    }
    steps = (long)llround(seconds / ts);
    if (steps < 1) {
        steps = 1;
    }

    /* Everything is allocated and initialised before the loop. */
    step_ns = malloc((size_t)steps * sizeof *step_ns);
    if (step_ns == NULL) {
        fprintf(stderr, "daq: cannot allocate the timing buffer for %ld steps\n", steps);
        return 2;
    }
    memset(step_ns, 0, (size_t)steps * sizeof *step_ns); /* touch every page now, not in the loop */
    if (trajectory_point_to_point(&move, MOVE_POSITIONS, (int)(sizeof MOVE_POSITIONS / sizeof MOVE_POSITIONS[0]),
                                  MOVE_VMAX, MOVE_AMAX, MOVE_JMAX, MOVE_DWELL) != 0
        || (DAQ_N_REF > 4 && trajectory_smooth(&move, MOVE_SNAP_RISE) != 0)
        || (DAQ_N_REF > 5 && trajectory_smooth(&move, MOVE_SNAP_RISE) != 0)) {
        fprintf(stderr, "daq: bad trajectory\n");
        free(step_ns);
        return 2;
    }
    config.period_s = ts;
    config.x_start = MOVE_POSITIONS[0];
    config.seed = seed;
    h = hal_open(&config);
    if (h == NULL) {
        free(step_ns);
        return 1;
    }
    daq_init(&controller);
    daq_velocity_init(&velocity);
    if (rt) {
        go_real_time();
    }
    fprintf(stderr, "daq: %ld steps of %lld ns; %s\n", steps, period_ns, hal_describe(h));
    fprintf(stderr, "daq: slow move %.2f m <-> %.2f m, vmax %.2f m/s, amax %.2f m/s^2, %.1f s a pass\n",
            MOVE_POSITIONS[0], MOVE_POSITIONS[1], MOVE_VMAX, MOVE_AMAX, trajectory_duration(&move));

    start_ns = now_ns() + period_ns; /* first deadline: one period from now */
    deadline_ns = start_ns;
    for (k = 0; k < steps; ++k) {
        double meas[3], y[4], ref[DAQ_N_REF], xv = 0.0, error;
        long long wake_ns, t0, t1, done_ns;
        int status, estimate_status;

        sleep_until(deadline_ns);
        wake_ns = now_ns();
        if (hal_read_sensors(h, meas) != 0) {
            failed = 1;
            break;
        }
        trajectory_sample(&move, (double)k * ts, ref);
        t0 = now_ns();
        estimate_status = daq_velocity_step(&velocity, meas, &y[1], NULL);
        y[0] = meas[0];
        y[2] = meas[1];
        y[3] = meas[2];
        status = daq_step(&controller, ref, y, &xv, NULL);
        t1 = now_ns();
        if (hal_write_valve(h, xv) != 0) {
            failed = 1;
            break;
        }
        done_ns = now_ns();

        /* Bookkeeping, after the valve has been written. */
        step_ns[k] = t1 - t0;
        sum_ns += t1 - t0;
        if (done_ns > deadline_ns + period_ns) {
            ++overruns;
        }
        if (wake_ns - deadline_ns > late_max_ns) {
            late_max_ns = wake_ns - deadline_ns;
        }
        if (t1 - t0 > second_max_ns) {
            second_max_ns = t1 - t0;
        }
        status_seen |= status;
        saturated += (status & DAQ_XV_SATURATED) != 0;
        if (estimate_status != 0) {
            fprintf(stderr, "daq: velocity estimate fault, status %d at t = %.3f s\n", estimate_status,
                    (double)k * ts);
            failed = 1;
            ++k;
            break;
        }
        if (status & (DAQ_NONFINITE_INPUT | DAQ_NUMERIC_FAULT)) {
            fprintf(stderr, "daq: controller fault, status %d at t = %.3f s\n", status, (double)k * ts);
            failed = 1;
            ++k;
            break;
        }
        error = fabs(y[0] - ref[0]);
        if (error > max_abs_error) {
            max_abs_error = error;
        }
        if (error > second_error) {
            second_error = error;
        }
        if ((k + 1) % report_every == 0) { /* progress, once a second */
            fprintf(stderr, "t %6.2f s  x %+8.5f m  xd %+8.5f m  |e|max %6.3f mm  xv %+6.3f V  "
                    "theta1 %.4f theta2 %+.4f  step max %lld ns  wake-up late max %lld us\n",
                    (double)(k + 1) * ts, y[0], ref[0], second_error * 1e3, xv,
                    controller.theta_hat[0], controller.theta_hat[1], second_max_ns, late_max_ns / 1000);
            second_error = 0.0;
            second_max_ns = 0;
        }
        deadline_ns += period_ns;
    }
    hal_close(h);
    steps = k;

    if (steps > 0) {
        long long p99, max;
        qsort(step_ns, (size_t)steps, sizeof *step_ns, compare_ns);
        p99 = step_ns[(size_t)ceil(0.99 * (double)steps) - 1];
        max = step_ns[steps - 1];
        fprintf(stderr, "daq: status bits seen %d, valve saturated in %ld steps, wake-up late max %lld us\n",
                status_seen, saturated, late_max_ns / 1000);
        printf("{\"steps\": %ld, \"step_ns_mean\": %.1f, \"step_ns_p99\": %lld, \"step_ns_max\": %lld, "
               "\"overruns\": %ld, \"max_abs_error_m\": %.6g}\n",
               steps, (double)sum_ns / (double)steps, p99, max, overruns, max_abs_error);
        fflush(stdout);
    }
    free(step_ns);
    return failed ? 1 : 0;
}
