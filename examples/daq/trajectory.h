/*
 * trajectory.h: the reference the loop tracks: jerk-limited point-to-point moves.
 *
 * The position is a piecewise cubic with constant jerk on each segment, so x1d and its first
 * three derivatives (what the controller takes as ref[4]) are exact at any time: no numerical
 * differentiation. A move from rest to rest accelerates with jerk +-jmax up to amax, cruises at
 * vmax, and decelerates the same way (7 segments; shorter moves do not reach vmax or amax).
 */
#ifndef TRAJECTORY_H
#define TRAJECTORY_H

#define TRAJECTORY_MAX_POSITIONS 8
#define TRAJECTORY_MAX_SEGMENTS (1 + 8 * (TRAJECTORY_MAX_POSITIONS - 1))

typedef struct {
    int n;                                        /* number of segments */
    int periodic;                                 /* ends where it starts: repeats forever */
    double start[TRAJECTORY_MAX_SEGMENTS + 1];    /* [s] segment i spans [start[i], start[i+1]) */
    double jerk[TRAJECTORY_MAX_SEGMENTS];         /* [m/s^3] constant on each segment */
    double knot[TRAJECTORY_MAX_SEGMENTS + 1][3];  /* x, v, a at each start[i] */
} trajectory;

/*
 * Rest-to-rest moves through positions[0..n_positions-1] [m] with limits vmax [m/s],
 * amax [m/s^2], jmax [m/s^3]: dwell/2 at rest at the start, dwell [s] after each move, and
 * dwell/2 at the end. When the last position equals the first the trajectory is periodic
 * (dwell between repetitions); otherwise it stays at the last position.
 * Returns 0, or -1 for bad arguments.
 */
int trajectory_point_to_point(trajectory *tr, const double *positions, int n_positions,
                              double vmax, double amax, double jmax, double dwell);

/* Length of one pass [s]. */
double trajectory_duration(const trajectory *tr);

/* ref = { x1d, dx1d, ddx1d, dddx1d } at time t [s] (t < 0: at rest at the start). */
void trajectory_sample(const trajectory *tr, double t, double ref[4]);

#endif /* TRAJECTORY_H */
