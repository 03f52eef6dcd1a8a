/*
 * trajectory.c: jerk-limited point-to-point moves and their smoothing; see trajectory.h.
 */
#include "trajectory.h"

#include <math.h>

/*
 * (x, x', ..., x^(n)) after tau seconds of a constant n-th derivative `top` from
 * k = (x, ..., x^(n-1)): each derivative the Taylor polynomial of the ones above it, in Horner
 * form (the operations of arcgen.sim.snap._polynomial). out has n + 1 entries.
 */
static void propagate(const double *k, int n, double top, double tau, double *out)
{
    int i, j;
    for (i = 0; i < n; ++i) {
        double value = top;
        for (j = n - 1; j >= i; --j) {
            value = k[j] + tau * value / (double)(j - i + 1);
        }
        out[i] = value;
    }
    out[n] = top;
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

static void add_segment(trajectory *tr, double duration, double top)
{
    const int i = tr->n++;
    double next[TRAJECTORY_MAX_ORDER + 1];
    int j;
    tr->top[i] = top;
    tr->start[i + 1] = tr->start[i] + duration;
    propagate(tr->knot[i], tr->order, top, duration, next);
    for (j = 0; j < tr->order; ++j) {
        tr->knot[i + 1][j] = next[j];
    }
}

/* Starts a trajectory of `order` at rest at x0. */
static void start_at_rest(trajectory *tr, int order, double x0)
{
    int j;
    tr->n = 0;
    tr->order = order;
    tr->start[0] = 0.0;
    for (j = 0; j < TRAJECTORY_MAX_ORDER; ++j) {
        tr->knot[0][j] = 0.0;
    }
    tr->knot[0][0] = x0;
}

int trajectory_point_to_point(trajectory *tr, const double *positions, int n_positions,
                              double vmax, double amax, double jmax, double dwell)
{
    int p, s;
    if (n_positions < 1 || n_positions > TRAJECTORY_MAX_POSITIONS || !(vmax > 0.0) || !(amax > 0.0)
        || !(jmax > 0.0) || !(dwell >= 0.0)) {
        return -1;
    }
    start_at_rest(tr, 3, positions[0]);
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

/*
 * The smoothing of arcgen.sim.snap.smoothed, operation for operation: each jump D of the top
 * derivative at time s becomes a new top derivative D/rise on [s, s + rise]; the events at one
 * time are summed first (in the order they arise), then applied in time order.
 */
int trajectory_smooth(trajectory *tr, double rise)
{
    double at_time[2 * (TRAJECTORY_MAX_SEGMENTS + 1)], change[2 * (TRAJECTORY_MAX_SEGMENTS + 1)];
    double durations[TRAJECTORY_MAX_SEGMENTS], values[TRAJECTORY_MAX_SEGMENTS];
    double value = 0.0, last = 0.0, tail, x0, end;
    int i, j, events = 0, count = 0, periodic;
    if (!(rise > 0.0) || !isfinite(rise) || tr->order >= TRAJECTORY_MAX_ORDER) {
        return -1;
    }
    for (i = 0; i <= tr->n; ++i) {
        const double before = i > 0 ? tr->top[i - 1] : 0.0, after = i < tr->n ? tr->top[i] : 0.0;
        const double rate = (after - before) / rise, at[2] = {tr->start[i], tr->start[i] + rise};
        int side;
        if (rate == 0.0) {
            continue;
        }
        for (side = 0; side < 2; ++side) { /* merged into an event at the same time, or a new one */
            j = 0;
            while (j < events && at_time[j] != at[side]) {
                ++j;
            }
            if (j == events) {
                at_time[events] = at[side];
                change[events++] = 0.0;
            }
            change[j] = change[j] + (side == 0 ? rate : -rate);
        }
    }
    for (i = 1; i < events; ++i) { /* insertion sort by time */
        const double t = at_time[i], c = change[i];
        for (j = i; j > 0 && at_time[j - 1] > t; --j) {
            at_time[j] = at_time[j - 1];
            change[j] = change[j - 1];
        }
        at_time[j] = t;
        change[j] = c;
    }
    for (i = 0; i < events; ++i) {
        if (at_time[i] > last) {
            if (count == TRAJECTORY_MAX_SEGMENTS) {
                return -1;
            }
            durations[count] = at_time[i] - last;
            values[count++] = value;
        }
        value += change[i];
        last = last > at_time[i] ? last : at_time[i];
    }
    end = tr->start[tr->n];
    tail = end + rise - last;
    if (tail > 0.0) {
        if (count == TRAJECTORY_MAX_SEGMENTS) {
            return -1;
        }
        durations[count] = tail;
        values[count++] = 0.0;
    }
    x0 = tr->knot[0][0];
    periodic = tr->periodic;
    start_at_rest(tr, tr->order + 1, x0);
    for (i = 0; i < count; ++i) {
        add_segment(tr, durations[i], values[i]);
    }
    tr->periodic = periodic;
    return 0;
}

double trajectory_duration(const trajectory *tr)
{
    return tr->start[tr->n];
}

void trajectory_sample(const trajectory *tr, double t, double *ref)
{
    const double end = tr->start[tr->n];
    double tau, top;
    int i = 0;
    if (t < 0.0) {
        t = 0.0;
    }
    if (t >= end) {
        t = tr->periodic && end > 0.0 ? fmod(t, end) : end;
    }
    while (i + 1 < tr->n && t >= tr->start[i + 1]) { /* at most a few hundred segments */
        ++i;
    }
    tau = t - tr->start[i];
    top = tr->top[i];
    if (t >= end) { /* after the last segment: at rest */
        i = tr->n;
        tau = 0.0;
        top = 0.0;
    }
    propagate(tr->knot[i], tr->order, top, tau, ref);
}
