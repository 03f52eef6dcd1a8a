/*
 * trajectory.h: the reference the loop tracks: jerk-limited point-to-point moves, made smoother
 * for a law that takes more derivatives (the valve step).
 *
 * The reference is piecewise polynomial with a constant top derivative on each segment: the jerk
 * (order 3) for the moves themselves, so x1d and its first three derivatives (what the paper's law
 * takes as ref[4]) are exact at any time: no numerical differentiation. A move from rest to rest
 * accelerates with jerk +-jmax up to amax, cruises at vmax, and decelerates the same way (7
 * segments; shorter moves do not reach vmax or amax). trajectory_smooth raises the order by one,
 * averaging the reference over a window of `rise` seconds (arcgen.sim.snap.smoothed, the
 * simulator's): snap-limited (order 4, ref[5]) for the valve step with a first-order valve,
 * crackle-limited (order 5, ref[6]) with a second-order one.
 */
#ifndef TRAJECTORY_H
#define TRAJECTORY_H

#define TRAJECTORY_MAX_POSITIONS 8
#define TRAJECTORY_MAX_ORDER 5
/* the moves' segments, then at most twice as many plus two with each smoothing */
#define TRAJECTORY_MAX_SEGMENTS (4 * (3 + 8 * (TRAJECTORY_MAX_POSITIONS - 1)))

typedef struct {
    int n;                                        /* number of segments */
    int order;                                    /* of the top derivative: 3 jerk, 4 snap, 5 crackle */
    int periodic;                                 /* ends where it starts: repeats forever */
    double start[TRAJECTORY_MAX_SEGMENTS + 1];    /* [s] segment i spans [start[i], start[i+1]) */
    double top[TRAJECTORY_MAX_SEGMENTS];          /* the top derivative, constant on each segment */
    double knot[TRAJECTORY_MAX_SEGMENTS + 1][TRAJECTORY_MAX_ORDER]; /* x and its derivatives below the top at start[i] */
} trajectory;

/*
 * Rest-to-rest moves through positions[0..n_positions-1] [m] with limits vmax [m/s],
 * amax [m/s^2], jmax [m/s^3]: dwell/2 at rest at the start, dwell [s] after each move, and
 * dwell/2 at the end. When the last position equals the first the trajectory is periodic
 * (dwell between repetitions); otherwise it stays at the last position. Order 3.
 * Returns 0, or -1 for bad arguments.
 */
int trajectory_point_to_point(trajectory *tr, const double *positions, int n_positions,
                              double vmax, double amax, double jmax, double dwell);

/*
 * One order smoother: the reference averaged over a window of rise [s] (each jump of the top
 * derivative rises linearly over rise). It visits the same positions at rest, rise/2 later, and
 * lasts rise longer. Returns 0, or -1 if rise is not positive or the order would exceed
 * TRAJECTORY_MAX_ORDER.
 */
int trajectory_smooth(trajectory *tr, double rise);

/* Length of one pass [s]. */
double trajectory_duration(const trajectory *tr);

/* ref = { x1d, dx1d, ..., the top derivative }, order + 1 entries, at time t [s] (t < 0: at rest at the start). */
void trajectory_sample(const trajectory *tr, double t, double *ref);

#endif /* TRAJECTORY_H */
