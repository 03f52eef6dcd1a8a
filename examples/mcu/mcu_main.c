/*
 * mcu_main.c: the generated float step on a Cortex-M, run under QEMU with semihosting.
 *
 * For each row of mcu_rows.h (operating points and fault rows, as float bit patterns) it runs the
 * step with theta_hat carried from row to row, starting at theta0, and prints the bit patterns of
 * xv and theta_hat and the status, so that the host can compare them with its own float build
 * exactly. It also counts the instructions of each row's step with SysTick: under QEMU with
 * `-icount shift=0` every instruction takes 1 ns of virtual time, and SysTick counts that time at
 * the CPU clock, so the count is deterministic. The step is repeated MCU_REPEAT times from the same
 * state (one tick is tens of instructions) and a loop that calls an empty function of the same
 * signature is subtracted. A calibration line gives the ticks of MCU_CAL_NOPS nop instructions.
 *
 * Output lines:
 *   cal <nops> <ticks> <MCU_REPEAT>
 *   row <i> <xv bits> <status> <theta_hat bits...> <ticks of MCU_REPEAT steps> <ticks of the empty loop>
 *   done <rows>
 */
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "mcu_rows.h"

#ifndef MCU_REPEAT
#define MCU_REPEAT 200
#endif
#define MCU_CAL_NOPS 40000

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_MASK 0x00FFFFFFu

int mcu_nothing(MCU_STATE *s, const MCU_REAL ref[4], const MCU_REAL y[4], MCU_REAL *xv, MCU_DIAG *diag);
int main(void);

/* An empty step: what the measuring loop costs without the step itself. */
__attribute__((noinline)) int mcu_nothing(MCU_STATE *s, const MCU_REAL ref[4], const MCU_REAL y[4], MCU_REAL *xv,
                                          MCU_DIAG *diag)
{
    __asm__ volatile("" : : "r"(s), "r"(ref), "r"(y), "r"(xv), "r"(diag) : "memory");
    return 0;
}

static uint32_t bits(MCU_REAL value)
{
    uint32_t u;
    memcpy(&u, &value, sizeof u);
    return u;
}

static MCU_REAL real_of(uint32_t u)
{
    MCU_REAL value;
    memcpy(&value, &u, sizeof value);
    return value;
}

static void systick_start(void)
{
    SYST_RVR = SYST_MASK;
    SYST_CVR = 0u;
    SYST_CSR = 5u; /* enabled, processor clock, no interrupt */
}

static uint32_t elapsed(uint32_t start, uint32_t end)
{
    return (start - end) & SYST_MASK; /* SysTick counts down */
}

typedef int (*step_function)(MCU_STATE *, const MCU_REAL[4], const MCU_REAL[4], MCU_REAL *, MCU_DIAG *);

/* Ticks of MCU_REPEAT calls of `step`, each from the same state. */
static uint32_t measure(step_function step, const MCU_STATE *from, const MCU_REAL ref[4], const MCU_REAL y[4])
{
    MCU_STATE s;
    MCU_REAL xv;
    uint32_t start, end;
    int r;
    start = SYST_CVR;
    for (r = 0; r < MCU_REPEAT; ++r) {
        s = *from;
        (void)step(&s, ref, y, &xv, NULL);
    }
    end = SYST_CVR;
    return elapsed(start, end);
}

int main(void)
{
    MCU_STATE s;
    uint32_t start, end;
    int i, j;
    systick_start();
    start = SYST_CVR;
    __asm__ volatile(".rept 40000\n\tnop\n\t.endr" : : : "memory");
    end = SYST_CVR;
    printf("cal %d %lu %d\n", MCU_CAL_NOPS, (unsigned long)elapsed(start, end), MCU_REPEAT);
    MCU_INIT(&s);
    for (i = 0; i < MCU_N_ROWS; ++i) {
        MCU_REAL ref[4], y[4], xv;
        uint32_t ticks_step, ticks_empty;
        int status;
        for (j = 0; j < 4; ++j) {
            ref[j] = real_of(mcu_rows[i][j]);
            y[j] = real_of(mcu_rows[i][4 + j]);
        }
        ticks_step = measure(MCU_STEP, &s, ref, y);
        ticks_empty = measure(mcu_nothing, &s, ref, y);
        status = MCU_STEP(&s, ref, y, &xv, NULL);
        printf("row %d %08lx %d", i, (unsigned long)bits(xv), status);
        for (j = 0; j < MCU_N_THETA; ++j) {
            printf(" %08lx", (unsigned long)bits(s.theta_hat[j]));
        }
        printf(" %lu %lu\n", (unsigned long)ticks_step, (unsigned long)ticks_empty);
    }
    printf("done %d\n", MCU_N_ROWS);
    return 0;
}
