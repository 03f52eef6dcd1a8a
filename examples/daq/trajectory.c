/*
 * trajectory.c: jerk-limited point-to-point moves; see trajectory.h.
 */
#include "trajectory.h"

#include <math.h>

/* x, v, a after tau seconds of constant jerk j from (x, v, a) = k. */
static void propagate(const double k[3], double j, double tau, double out[3])
{
    out[0] = k[0] + tau * (k[1] + tau * (k[2] / 2.0 + tau * j / 6.0));
    out[1] = k[1] + tau * (k[2] + tau * j / 2.0);
    out[2] = k[2] + tau * j;
}

/* Jerk time tj and constant-acceleration time ta of a speed-up from rest to v. */
static void speed_up(double v, double amax, double jmax, double *tj, double *ta)
{
    if (v <= amax * amax / jmax) { /* amax is not reached */
        *tj = sqrt(v / jmax);
        *ta = 0.0;
    } else {
        *tj = amax / jmax;
        *ta = v / amax - amax / jmax;
    }
}

/*
 * The 7 segments of a rest-to-rest move over distance (signed): jerk +j for tj, 0 for ta,
 * -j for tj, cruise for tv, then the mirror image. The peak velocity is vmax when the distance
 * allows it, else the largest v whose speed-up and slow-down cover the distance.
 */
static void move_segments(double distance, double vmax, double amax, double jmax,
                          double durations[7], double jerks[7])
{
    const double d = fabs(distance);
    const double sign = distance >= 0.0 ? 1.0 : -1.0;
    double v = vmax, tj, ta, tv, j;
    speed_up(vmax, amax, jmax, &tj, &ta);
    if (vmax * (2.0 * tj + ta) > d) { /* no cruise: the peak velocity stays below vmax */
        v = pow(d * sqrt(jmax) / 2.0, 2.0 / 3.0);
        if (v > amax * amax / jmax) {
            const double r = amax / jmax;
            v = amax / 2.0 * (-r + sqrt(r * r + 4.0 * d / amax));
        }
        speed_up(v, amax, jmax, &tj, &ta);
    }
    tv = v > 0.0 ? d / v - (2.0 * tj + ta) : 0.0;
    if (tv < 0.0) {
        tv = 0.0;
    }
    j = tj > 0.0 ? sign * v / (tj * (tj + ta)) : 0.0; /* = +-jmax up to rounding */
    durations[0] = tj; durations[1] = ta; durations[2] = tj; durations[3] = tv;
    durations[4] = tj; durations[5] = ta; durations[6] = tj;
    jerks[0] = j; jerks[1] = 0.0; jerks[2] = -j; jerks[3] = 0.0;
    jerks[4] = -j; jerks[5] = 0.0; jerks[6] = j;
}

static void add_segment(trajectory *tr, double duration, double jerk)
{
    const int i = tr->n++;
    tr->jerk[i] = jerk;
    tr->start[i + 1] = tr->start[i] + duration;
    propagate(tr->knot[i], jerk, duration, tr->knot[i + 1]);
}

int trajectory_point_to_point(trajectory *tr, const double *positions, int n_positions,
                              double vmax, double amax, double jmax, double dwell)
{
    int p, s;
    if (n_positions < 1 || n_positions > TRAJECTORY_MAX_POSITIONS || !(vmax > 0.0) || !(amax > 0.0)
        || !(jmax > 0.0) || !(dwell >= 0.0)) {
        return -1;
    }
    tr->n = 0;
    tr->start[0] = 0.0;
    tr->knot[0][0] = positions[0];
    tr->knot[0][1] = 0.0;
    tr->knot[0][2] = 0.0;
    add_segment(tr, dwell / 2.0, 0.0);
    for (p = 1; p < n_positions; ++p) {
        double durations[7], jerks[7];
        move_segments(positions[p] - positions[p - 1], vmax, amax, jmax, durations, jerks);
        for (s = 0; s < 7; ++s) {
            add_segment(tr, durations[s], jerks[s]);
        }
        add_segment(tr, p + 1 < n_positions ? dwell : dwell / 2.0, 0.0);
    }
    tr->periodic = n_positions > 1 && positions[n_positions - 1] == positions[0];
    return 0;
}

double trajectory_duration(const trajectory *tr)
{
    return tr->start[tr->n];
}

void trajectory_sample(const trajectory *tr, double t, double ref[4])
{
    const double end = tr->start[tr->n];
    double k[3], tau, j;
    int i = 0;
    if (t < 0.0) {
        t = 0.0;
    }
    if (t >= end) {
        t = tr->periodic && end > 0.0 ? fmod(t, end) : end;
    }
    while (i + 1 < tr->n && t >= tr->start[i + 1]) { /* at most a few dozen segments */
        ++i;
    }
    tau = t - tr->start[i];
    j = tr->jerk[i];
    if (t >= end) { /* after the last segment: at rest */
        i = tr->n;
        tau = 0.0;
        j = 0.0;
    }
    k[0] = tr->knot[i][0];
    k[1] = tr->knot[i][1];
    k[2] = tr->knot[i][2];
    ref[0] = k[0] + tau * (k[1] + tau * (k[2] / 2.0 + tau * j / 6.0));
    ref[1] = k[1] + tau * (k[2] + tau * j / 2.0);
    ref[2] = k[2] + tau * j;
    ref[3] = j;
}
