/*
 * hal.h: the hardware the control loop talks to, and nothing more.
 *
 * One implementation is linked into the program: hal_sim.c (a simulated cylinder, the default)
 * or a file of your own for a DAQ board (see README.md). All values are SI: metres, m/s,
 * pascals, volts. The loop calls, once per sample period:
 *
 *     hal_read_sensors(h, y);      y = { x1, x2, P1, P2 }
 *     ... controller step ...
 *     hal_write_valve(h, xv);
 *
 * Functions return 0 on success and a negative number on failure; the loop stops on failure
 * and writes 0 V to the valve.
 */
#ifndef HAL_H
#define HAL_H

/* Settings the loop passes to hal_open. */
typedef struct {
    double period_s;     /* sample period [s]: the loop calls read/write once per period */
    double x_start;      /* simulation only: where the rod starts [m] (a real board ignores it) */
    unsigned long seed;  /* simulation only: seed of the sensor noise */
} hal_config;

/* Each implementation defines struct hal (its device handles, filters, ...). */
typedef struct hal hal;

/* Open the hardware; the valve is at 0 V afterwards. NULL on failure (the reason on stderr). */
hal *hal_open(const hal_config *config);

/* A one-line description of the implementation, for the log. */
const char *hal_describe(const hal *h);

/*
 * meas[0] = x1 [m] rod position, meas[1] = P1 [Pa] head-end pressure, meas[2] = P2 [Pa] rod-end
 * pressure. The velocity the controller needs is not read: the loop estimates it with the
 * generated <name>_velocity step, the estimate the controller's loop check and design assume.
 */
int hal_read_sensors(hal *h, double meas[3]);

/* Command the servovalve [V]; it holds the value until the next call. */
int hal_write_valve(hal *h, double volts);

/* Valve to 0 V, release the hardware. h may be NULL. */
void hal_close(hal *h);

#endif /* HAL_H */
