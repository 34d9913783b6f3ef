/* harness.c - run the real stepper firmware ELF under simavr with a motor and crank model.
 *
 * usage: stepper_sim [options] stepper.elf
 *   --steps-per-rev N   full steps per motor revolution          (200)
 *   --microsteps N      driver microstep setting                  (16)
 *   --ratio R           motor revolutions per crank revolution    (1.0)
 *   --direction D       +1: motor positive turns the crank positive, -1: reverse (1)
 *   --index-width W     index sensor active for crank phase in [0, W) rev (0.005)
 *   --crank-start P     crank phase at start, rev                 (0.25)
 *   --speed X           simulated seconds per wall second; 0 = unthrottled (1.0)
 *   --rt-priority N     run under SCHED_RR at priority N (1..99) when the OS allows it, else
 *                       --nice; 0 = do not ask (0). Set before simavr's threads start, so
 *                       uart_pty's thread inherits it. Never with --speed 0 (it would spin).
 *   --nice N            nice value to ask for when SCHED_RR is refused or not asked (0)
 *   --catch-up S        a lag behind the wall clock up to S seconds is caught up by running
 *                       unthrottled; a larger one is given up: the pacing restarts from now,
 *                       so AVR time falls behind wall time by it (stats lag_*) (0.05)
 *   --mjcf FILE --joint NAME --pull-out T [...]  turn the crank of a MuJoCo model: the
 *                       motor's torque (crank_world.c, options there) drives the crank
 *                       joint every world tick of simulated time; steps the rotor cannot
 *                       follow are missed by the physics ("slip" in stats: commanded minus
 *                       rotor microsteps), and the index sensor reads the MuJoCo crank.
 *                       Without --mjcf the crank follows every enabled step exactly.
 *
 * UART0 is bridged to a pty by simavr's uart_pty part. stdout carries, first,
 * one line "port: /dev/pts/N" (the pty to open; the /tmp/simavr-uart0 symlink
 * that uart_pty also makes is shared by all harnesses, so do not rely on it),
 * then one JSON object per line in answer to commands read from stdin:
 *   stats   counters (below)            mark   restart the measurement window
 *   reset   reset the AVR (like the reset pin / a brown-out)
 *   peek A N  N bytes of data space from address A (debugging)
 *   quit    exit (also on EOF or SIGTERM); a final stats line is printed
 * simavr's own messages go to stderr.
 *
 * Scheduling: stats "sched" is "rr" (SCHED_RR, "sched_priority"), "nice" ("nice") or
 * "normal", whichever the harness got. "lag_total_s", "lag_max_s", "lag_events": the wall time
 * given up behind the clock (a starved harness), see --catch-up. "last_rx_cycle": the cycle at
 * which the last byte from the host entered the AVR's UART (0: none yet).
 *
 * Pin-level truth (independent of what the firmware reports): every rising edge
 * of STEP while EN is low (driver enabled) moves the motor one microstep in the
 * direction given by DIR (high = positive). Edges while EN is high are counted
 * as "ignored". EN is modelled with the external pull-up described in
 * mechhw/firmware/board.h: a pin that is not an output reads high (disabled).
 * Times are in simulated CPU cycles (16 MHz).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <sched.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"
#include "avr_extint.h"
#include "avr_ioport.h"
#include "avr_uart.h"
#include "uart_pty.h"

#include "board.h"
#include "crank_world.h"

#define FREQ 16000000ULL

static avr_t *avr;
static int trace; /* STEPPER_SIM_TRACE=1: every step on stderr */
static uart_pty_t pty;
static volatile sig_atomic_t quit_flag;

/* model parameters */
static int steps_per_rev = 200, microsteps = 16;
static int direction = 1;
static double ratio = 1.0, index_width = 0.005, crank_start = 0.25, speed = 1.0;
static double usteps_per_crank_rev;

/* pin-level observations */
static uint8_t step_level, dir_level;
static uint64_t steps_total, steps_ignored, steps_pos, steps_neg;
static int64_t motor_pos; /* net microsteps moved (enabled edges only) */
static uint64_t last_rise, first_step_cycle, last_step_cycle, min_interval = UINT64_MAX;
static uint64_t min_pulse = UINT64_MAX, min_dir_setup = UINT64_MAX, last_dir_change;
static uint8_t dir_changed;
static int index_level = 1;
static avr_irq_t *index_irq;
static uint64_t resets;
/* measurement window (restarted by "mark") */
static uint64_t w_steps, w_first, w_last, w_min_interval = UINT64_MAX, w_start_cycle;
static int64_t w_start_pos;
/* throttle */
static double lag_total_s, lag_max_s, catch_up_s = 0.05;
static uint64_t lag_events;
/* scheduling asked for and got */
static int rt_priority, nice_value;
static const char *sched_got = "normal";
static int sched_prio_got, nice_got;
/* host -> AVR bytes */
static uint64_t last_rx_cycle, rx_bytes;

static double wall_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static int en_active(void)
{
    uint8_t ddr = avr->data[BOARD_DDRD_ADDR], port = avr->data[BOARD_PORTD_ADDR];
    if (!(ddr & (1 << BOARD_EN_BIT)))
        return 0; /* pulled up externally: disabled */
    return !(port & (1 << BOARD_EN_BIT));
}

/* Drive the index pin from outside. simavr re-asserts the internal pull-up on every
 * PORTD write, so the level is also registered as an "external" pull that wins. */
static void drive_index(void)
{
    avr_ioport_external_t ext = {.name = BOARD_STEP_PORT_LETTER, .mask = 1 << BOARD_INDEX_BIT,
                                 .value = (uint8_t)(index_level << BOARD_INDEX_BIT)};
    avr_ioctl(avr, AVR_IOCTL_IOPORT_SET_EXTERNAL(BOARD_STEP_PORT_LETTER), &ext);
    avr_raise_irq(index_irq, index_level);
}

/* the crank now, rev: the MuJoCo crank, or the ideal one that follows every step */
static double crank_now(void)
{
    return cw_active() ? cw_crank_rev() : crank_start + direction * (double)motor_pos / usteps_per_crank_rev;
}

static void update_index(void)
{
    double crank = crank_now();
    double frac = crank - floor(crank);
    /* guard against 0.99999999 from rounding at exact multiples */
    if (frac > 1.0 - 1e-9)
        frac = 0.0;
    int level = frac < index_width ? 0 : 1; /* active low */
    if (level != index_level) {
        index_level = level;
        drive_index();
    }
}

/* one world tick: the motor's torque on the MuJoCo crank, then the index from it */
static avr_cycle_count_t world_tick(struct avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)param;
    cw_step(motor_pos, en_active());
    update_index();
    return when + (avr_cycle_count_t)llround(cw_tick_s() * (double)a->frequency);
}

static void step_cb(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    uint64_t now = avr->cycle;
    value = value ? 1 : 0;
    if (value == step_level)
        return;
    step_level = value;
    if (!value) {
        if (now - last_rise < min_pulse)
            min_pulse = now - last_rise;
        return;
    }
    last_rise = now;
    if (!en_active()) {
        steps_ignored++;
        return;
    }
    if (steps_total && now - last_step_cycle < min_interval)
        min_interval = now - last_step_cycle;
    if (w_steps && now - w_last < w_min_interval)
        w_min_interval = now - w_last;
    if (!steps_total)
        first_step_cycle = now;
    if (!w_steps)
        w_first = now;
    if (dir_changed) {
        if (now - last_dir_change < min_dir_setup)
            min_dir_setup = now - last_dir_change;
        dir_changed = 0;
    }
    if (trace)
        fprintf(stderr, "step %llu %llu\n", (unsigned long long)now, (unsigned long long)(now - last_step_cycle));
    steps_total++;
    w_steps++;
    last_step_cycle = now;
    w_last = now;
    if (dir_level) {
        motor_pos++;
        steps_pos++;
    } else {
        motor_pos--;
        steps_neg++;
    }
    update_index();
}

static void dir_cb(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    value = value ? 1 : 0;
    if (value != dir_level) {
        dir_level = value;
        last_dir_change = avr->cycle;
        dir_changed = 1;
    }
}

static void print_stats(const char *event)
{
    double crank = crank_now();
    long long slip = cw_active() ? (long long)cw_slip_usteps(motor_pos) : 0;
    printf("{\"event\": \"%s\", \"slip\": %lld, \"cycle\": %llu, \"sim_s\": %.9f, \"steps\": %llu, "
           "\"steps_pos\": %llu, \"steps_neg\": %llu, \"ignored\": %llu, \"position\": %lld, "
           "\"crank_rev\": %.9f, \"enabled\": %s, \"index_active\": %s, "
           "\"first_step_cycle\": %llu, \"last_step_cycle\": %llu, \"min_interval_cycles\": %llu, "
           "\"min_pulse_cycles\": %llu, \"min_dir_setup_cycles\": %llu, "
           "\"w_steps\": %llu, \"w_first_cycle\": %llu, \"w_last_cycle\": %llu, "
           "\"w_min_interval_cycles\": %llu, \"w_start_cycle\": %llu, \"w_position\": %lld, "
           "\"resets\": %llu, \"lag_total_s\": %.6f, \"lag_max_s\": %.6f, \"lag_events\": %llu, \"state\": %d, "
           "\"uart_xon\": %d, \"pc\": %u, \"max_rate_hz\": %.3f, \"sched\": \"%s\", \"sched_priority\": %d, "
           "\"nice\": %d, \"last_rx_cycle\": %llu, \"rx_bytes\": %llu",
           event, slip, (unsigned long long)avr->cycle, (double)avr->cycle / FREQ,
           (unsigned long long)steps_total, (unsigned long long)steps_pos,
           (unsigned long long)steps_neg, (unsigned long long)steps_ignored,
           (long long)motor_pos, crank, en_active() ? "true" : "false",
           index_level ? "false" : "true", (unsigned long long)first_step_cycle,
           (unsigned long long)last_step_cycle,
           (unsigned long long)(min_interval == UINT64_MAX ? 0 : min_interval),
           (unsigned long long)(min_pulse == UINT64_MAX ? 0 : min_pulse),
           (unsigned long long)(min_dir_setup == UINT64_MAX ? 0 : min_dir_setup),
           (unsigned long long)w_steps, (unsigned long long)w_first, (unsigned long long)w_last,
           (unsigned long long)(w_min_interval == UINT64_MAX ? 0 : w_min_interval),
           (unsigned long long)w_start_cycle, (long long)(motor_pos - w_start_pos),
           (unsigned long long)resets, lag_total_s, lag_max_s, (unsigned long long)lag_events, avr->state,
           pty.xon, avr->pc, min_interval == UINT64_MAX ? 0.0 : (double)FREQ / (double)min_interval,
           sched_got, sched_prio_got, nice_got, (unsigned long long)last_rx_cycle,
           (unsigned long long)rx_bytes);
    cw_print_fields(stdout, motor_pos);
    printf("}\n");
    fflush(stdout);
}

static void mark_window(void)
{
    w_steps = w_first = w_last = 0;
    w_min_interval = UINT64_MAX;
    w_start_cycle = avr->cycle;
    w_start_pos = motor_pos;
}

static void do_reset(void)
{
    avr_reset(avr);
    resets++;
    step_level = 0;
    /* the sensor still sees the crank where it is; the world keeps turning */
    drive_index();
    if (cw_active())
        avr_cycle_timer_register(avr, 1, world_tick, NULL);
}

/* uart_pty feeds bytes only while it believes the UART said XON. After a reset (ours,
 * or the firmware's own watchdog reboot) the UART may not say it again until the
 * firmware reads a byte, which it then never gets. If the receiver is on and uart_pty
 * has been in XOFF for 2 ms of simulated time (a running firmware drains its 64-byte
 * FIFO far faster), raise XON for it. */
#define UCSR0B_ADDR 0xC1
#define RXEN0_BIT 4
static void watch_uart_enable(void)
{
    static uint64_t xoff_since;
    int on = (avr->data[UCSR0B_ADDR] >> RXEN0_BIT) & 1;
    if (!on || pty.xon) {
        xoff_since = 0;
        return;
    }
    if (!xoff_since)
        xoff_since = avr->cycle;
    else if (avr->cycle - xoff_since > FREQ / 500) {
        avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), 1);
        xoff_since = 0;
    }
}

/* a byte from the host enters the AVR's UART (uart_pty raises the input IRQ as it feeds it) */
static void rx_cb(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)value;
    (void)param;
    last_rx_cycle = avr->cycle;
    rx_bytes++;
}

/* SCHED_RR at rt_priority, else the nice value asked for, else as started; records what it got.
 * A paced harness needs a steady ~15 % of a core: at normal priority beside CPU hogs it is
 * starved and falls behind the wall clock. */
static void raise_priority(void)
{
    if (rt_priority > 0 && speed > 0) {
        struct sched_param sp = {.sched_priority = rt_priority};
        if (sched_setscheduler(0, SCHED_RR, &sp) == 0) {
            sched_got = "rr";
            sched_prio_got = rt_priority;
        }
    }
    if (strcmp(sched_got, "rr") != 0 && nice_value != 0) {
        errno = 0;
        if (setpriority(PRIO_PROCESS, 0, nice_value) == 0)
            sched_got = "nice";
    }
    errno = 0;
    nice_got = getpriority(PRIO_PROCESS, 0);
}

static void on_signal(int sig)
{
    (void)sig;
    quit_flag = 1;
}

static char cmdbuf[256];
static size_t cmdlen;

static void poll_stdin(void)
{
    struct pollfd pfd = {.fd = 0, .events = POLLIN};
    while (poll(&pfd, 1, 0) > 0) {
        if (pfd.revents & (POLLHUP | POLLERR | POLLNVAL) && !(pfd.revents & POLLIN)) {
            quit_flag = 1;
            return;
        }
        char c;
        ssize_t r = read(0, &c, 1);
        if (r <= 0) {
            quit_flag = 1;
            return;
        }
        if (c != '\n') {
            if (cmdlen < sizeof(cmdbuf) - 1)
                cmdbuf[cmdlen++] = c;
            continue;
        }
        cmdbuf[cmdlen] = 0;
        cmdlen = 0;
        if (!strcmp(cmdbuf, "stats"))
            print_stats("stats");
        else if (!strcmp(cmdbuf, "mark")) {
            mark_window();
            print_stats("mark");
        } else if (!strcmp(cmdbuf, "reset")) {
            do_reset();
            print_stats("reset");
        } else if (!strncmp(cmdbuf, "peek ", 5)) {
            /* peek ADDR N: N bytes of data space (RAM/IO) from ADDR, for debugging */
            unsigned addr = 0, n = 1;
            sscanf(cmdbuf + 5, "%i %u", &addr, &n);
            printf("{\"event\": \"peek\", \"addr\": %u, \"pc\": %u, \"bytes\": [", addr, avr->pc);
            for (unsigned i = 0; i < n && addr + i <= avr->ramend; i++)
                printf("%s%u", i ? ", " : "", avr->data[addr + i]);
            printf("]}\n");
            fflush(stdout);
        } else if (!strcmp(cmdbuf, "quit"))
            quit_flag = 1;
        else {
            printf("{\"event\": \"error\", \"message\": \"unknown command\"}\n");
            fflush(stdout);
        }
    }
}

/* Sleeping is handled by the wall-clock throttle, not by simavr's usleep. */
static void no_sleep(avr_t *a, avr_cycle_count_t how_long)
{
    (void)a;
    (void)how_long;
}

static void usage(void)
{
    fprintf(stderr, "usage: stepper_sim [--steps-per-rev N] [--microsteps N] [--ratio R] "
                    "[--direction 1|-1] [--index-width REV] [--crank-start REV] [--speed X] "
                    "[--rt-priority N] [--nice N] [--catch-up S] stepper.elf\n");
    exit(2);
}

int main(int argc, char **argv)
{
    const char *elf = NULL;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--steps-per-rev") && v)
            steps_per_rev = atoi(v), i++;
        else if (!strcmp(a, "--microsteps") && v)
            microsteps = atoi(v), i++;
        else if (!strcmp(a, "--ratio") && v)
            ratio = atof(v), i++;
        else if (!strcmp(a, "--direction") && v)
            direction = atoi(v) < 0 ? -1 : 1, i++;
        else if (!strcmp(a, "--index-width") && v)
            index_width = atof(v), i++;
        else if (!strcmp(a, "--crank-start") && v)
            crank_start = atof(v), i++;
        else if (!strcmp(a, "--speed") && v)
            speed = atof(v), i++;
        else if (!strcmp(a, "--rt-priority") && v)
            rt_priority = atoi(v), i++;
        else if (!strcmp(a, "--nice") && v)
            nice_value = atoi(v), i++;
        else if (!strcmp(a, "--catch-up") && v)
            catch_up_s = atof(v), i++;
        else if (cw_option(a, v))
            i++;
        else if (a[0] == '-')
            usage();
        else
            elf = a;
    }
    if (!elf || steps_per_rev <= 0 || microsteps <= 0 || ratio <= 0 || rt_priority < 0 || rt_priority > 99 ||
        catch_up_s < 0)
        usage();
    raise_priority(); /* before simavr starts uart_pty's thread, which inherits it */
    trace = getenv("STEPPER_SIM_TRACE") && atoi(getenv("STEPPER_SIM_TRACE"));
    usteps_per_crank_rev = (double)steps_per_rev * microsteps * ratio;
    cw_open(steps_per_rev, microsteps, ratio, direction, crank_start);

    /* simavr prints banners on stdout: keep stdout for our own protocol until the
     * port line (they go to stderr meanwhile) */
    fflush(stdout);
    int saved_stdout = dup(1);
    dup2(2, 1);

    elf_firmware_t fw;
    memset(&fw, 0, sizeof(fw));
    if (elf_read_firmware(elf, &fw) != 0) {
        fprintf(stderr, "stepper_sim: cannot read firmware %s\n", elf);
        return 1;
    }
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) {
        fprintf(stderr, "stepper_sim: simavr has no atmega328p core\n");
        return 1;
    }
    avr_init(avr);
    avr->frequency = FREQ;
    avr_load_firmware(avr, &fw);
    avr->frequency = FREQ;
    avr->sleep = no_sleep;
    /* INT0/INT1 share PD2/PD3 (STEP/DIR). simavr polls a low INTn pin every few
     * cycles to model level-triggered interrupts, even with the interrupt off;
     * the firmware never uses them, and the polling made the simulation ~10x slower. */
    avr_extint_set_strict_lvl_trig(avr, 0, 0);
    avr_extint_set_strict_lvl_trig(avr, 1, 0);

    uart_pty_init(avr, &pty);
    uart_pty_connect(&pty, '0');
    if (!pty.port[0].s) {
        fprintf(stderr, "stepper_sim: no pty\n");
        return 1;
    }
    /* Put the slave side in raw mode now and keep it open: the client may not have
     * opened it yet (cooked mode would echo our bytes back), and an open slave keeps
     * the master readable while the client closes and reopens. */
    int slave = open(pty.port[0].slavename, O_RDWR | O_NOCTTY);
    if (slave >= 0) {
        struct termios tio;
        tcgetattr(slave, &tio);
        cfmakeraw(&tio);
        tcsetattr(slave, TCSANOW, &tio);
    }

    avr_irq_t *step_irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(BOARD_STEP_PORT_LETTER), BOARD_STEP_BIT);
    avr_irq_t *dir_irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(BOARD_STEP_PORT_LETTER), BOARD_DIR_BIT);
    index_irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(BOARD_STEP_PORT_LETTER), BOARD_INDEX_BIT);
    avr_irq_register_notify(step_irq, step_cb, NULL);
    avr_irq_register_notify(dir_irq, dir_cb, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT), rx_cb, NULL);
    index_level = 1;
    update_index();
    drive_index();
    if (cw_active())
        avr_cycle_timer_register(avr, 1, world_tick, NULL);

    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    signal(SIGPIPE, SIG_IGN);

    fflush(stdout);
    dup2(saved_stdout, 1);
    close(saved_stdout);
    printf("port: %s\n", pty.port[0].slavename);
    fflush(stdout);

    double w0 = wall_now();
    uint64_t c0 = avr->cycle;
    while (!quit_flag) {
        for (int i = 0; i < 1000; i++) {
            int st = avr_run(avr);
            if (st == cpu_Done || st == cpu_Crashed) {
                fprintf(stderr, "stepper_sim: core state %d at cycle %llu: resetting\n", st,
                        (unsigned long long)avr->cycle);
                do_reset();
                break;
            }
        }
        if (speed > 0) {
            double sim = (double)(avr->cycle - c0) / FREQ / speed;
            double wall = wall_now() - w0;
            double ahead = sim - wall;
            if (ahead > 0.0005) {
                struct timespec ts = {0, (long)(ahead * 1e9)};
                nanosleep(&ts, NULL);
            } else if (ahead < -catch_up_s) {
                /* far behind (starved of CPU): give up catching up, note it. AVR time then
                 * lags wall time by it, as a clock that stopped for a while: it never runs
                 * faster than wall time except to catch up a lag of at most catch_up_s. */
                lag_total_s += -ahead;
                lag_events++;
                if (-ahead > lag_max_s)
                    lag_max_s = -ahead;
                w0 = wall_now();
                c0 = avr->cycle;
            }
        }
        poll_stdin();
        watch_uart_enable();
    }
    print_stats("exit");
    /* not uart_pty_stop(): it joins a thread that may miss its wake-up signal */
    fflush(stdout);
    fflush(stderr);
    _exit(0);
}
