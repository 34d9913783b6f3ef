/* crank_world.h - the stepper motor's physics and the crank it turns, co-simulated in MuJoCo.
 *
 * No simavr here: the harness calls cw_step() every world tick of simulated AVR time with
 * the commanded microstep position (pin-level step count) and the EN state, and reads the
 * crank back. See crank_world.c for the motor model and units.
 */
#ifndef CRANK_WORLD_H
#define CRANK_WORLD_H

#include <stdint.h>
#include <stdio.h>

/* Consume one command-line option (name `a`, value `v`, may be NULL); returns 1 when it
 * is a world option (its value used), 0 when not ours. Exits 2 on a bad value. */
int cw_option(const char *a, const char *v);

/* Open the world once the options are read (no-op without --mjcf); exits 2 on a bad
 * model. steps_per_rev full steps per motor rev, microsteps per full step, ratio motor
 * rev per crank rev, direction +-1, crank_start rev (used without --qpos). */
void cw_open(int steps_per_rev, int microsteps, double ratio, int direction, double crank_start);

/* 1 when a MuJoCo crank is being turned. */
int cw_active(void);

/* Simulated seconds per world tick (the harness's cycle-timer period). */
double cw_tick_s(void);

/* Advance one tick: commanded position `motor_pos` (microsteps, pin-level), driver on if
 * `enabled`. */
void cw_step(int64_t motor_pos, int enabled);

/* MuJoCo crank angle, crank revolutions from the model's reference pose (design phase 0). */
double cw_crank_rev(void);

/* Commanded minus rotor position, microsteps (rounded); and in whole electrical periods. */
int64_t cw_slip_usteps(int64_t motor_pos);
int64_t cw_slip_periods(int64_t motor_pos);

/* JSON fields (", \"k\": v" ...) of the world for the stats line; "noncircular" maps each
 * non-circular coupling (equality name) to [theta_a, theta_b, theta_a - g(theta_b)], rad
 * from the reference pose. */
void cw_print_fields(FILE *f, int64_t motor_pos);

#endif
