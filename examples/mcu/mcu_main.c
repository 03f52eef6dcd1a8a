/*
 * mcu_main.c: the generated float step on a Cortex-M, run under QEMU with semihosting.
 *
 * For each row of mcu_rows.h (operating points and fault rows, as float bit patterns) it runs the
 * step with every state carried from row to row, starting at the step's init, and prints the bit
 * patterns of the command and of every state entry and the status, so that the host can compare
 * them with its own float build exactly. The step's arrays, its call and its state entries come
 * from mcu_rows.h (generated from the build's IR): this file has no array sizes or names. It also
 * counts the instructions of each row's step with SysTick: under QEMU with `-icount shift=0` every
 * instruction takes 1 ns of virtual time, and SysTick counts that time at the CPU clock, so the
 * count is deterministic. The step is repeated MCU_REPEAT times from the same state (one tick is
 * tens of instructions) and the same loop calling an empty function of the same signature
 * (mcu_nothing, the same call) is subtracted. A calibration line gives the ticks of MCU_CAL_NOPS nop
 * instructions.
 *
 * Output lines:
 *   cal <nops> <ticks> <MCU_REPEAT>
 *   row <i> <command bits> <status> <state entry bits...> <ticks of MCU_REPEAT steps> <ticks of the empty loop>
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

int main(void);

static uint32_t bits(MCU_REAL value)
{
    uint32_t u;
    memcpy(&u, &value, sizeof u);
    return u;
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

/* Ticks of MCU_REPEAT calls of `step`, each from the same state. */
static uint32_t measure(mcu_step_function step, const MCU_STATE *from, const mcu_inputs *in)
{
    MCU_STATE s;
    MCU_REAL command;
    uint32_t start, end;
    int r;
    start = SYST_CVR;
    for (r = 0; r < MCU_REPEAT; ++r) {
        s = *from;
        (void)MCU_CALL(step, &s, in, &command);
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
        mcu_inputs in;
        MCU_REAL command, entries[MCU_N_STATE_ENTRIES];
        uint32_t ticks_step, ticks_empty;
        int status;
        mcu_unpack(i, &in);
        ticks_step = measure(MCU_STEP, &s, &in);
        ticks_empty = measure(mcu_nothing, &s, &in);
        status = MCU_CALL(MCU_STEP, &s, &in, &command);
        mcu_state_entries(&s, entries);
        printf("row %d %08lx %d", i, (unsigned long)bits(command), status);
        for (j = 0; j < MCU_N_STATE_ENTRIES; ++j) {
            printf(" %08lx", (unsigned long)bits(entries[j]));
        }
        printf(" %lu %lu\n", (unsigned long)ticks_step, (unsigned long)ticks_empty);
    }
    printf("done %d\n", MCU_N_ROWS);
    return 0;
}
