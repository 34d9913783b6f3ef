"""The real firmware ELF under simavr, driven with raw frames.

Truth comes from the harness: it counts rising STEP edges while EN is low and
times them in simulated CPU cycles (16 MHz), independently of what the firmware
reports about itself.
"""

import time

import pytest

from mechhw.drivers.sim.stepper_sim import StepperSim
from mechhw.firmware import protocol as P
from tests.fakes.stepper_fixtures import TICK, RawClient, raw, require_toolchain, sim, wait_cycles  # noqa: F401


def test_identify(raw):
    ident = P.parse_identify(raw.ok(P.req_identify()))
    assert ident.proto == P.VERSION and ident.tick_hz == 16_000_000
    assert ident.queue_size == P.QUEUE_SIZE and ident.baud == 250_000
    assert 1 <= ident.frames <= 3  # connect + this one: freshly booted


def test_enable_drives_the_en_pin(raw, sim):
    assert sim.stats()["enabled"] is False
    raw.ok(P.req_enable(True))
    assert sim.stats()["enabled"] is True
    assert raw.status().has(P.FLAG_ENABLED)
    raw.ok(P.req_enable(False))
    assert sim.stats()["enabled"] is False


def test_queued_move_position_equals_pins(raw, sim):
    raw.ok(P.req_enable(True))
    n = 1234
    raw.ok(P.req_queue_step(P.DIR_POSITIVE, 1600, 1000, 0))
    raw.ok(P.req_queue_step(P.DIR_POSITIVE, 1600, n - 1000, 0))
    st = raw.wait_idle()
    s = sim.stats()
    assert st.position == n
    assert s["steps"] == n and s["position"] == n and s["ignored"] == 0
    raw.ok(P.req_queue_step(P.DIR_NEGATIVE, 1600, 234, 0))
    st = raw.wait_idle()
    s = sim.stats()
    assert st.position == s["position"] == 1000
    assert s["steps_neg"] == 234
    assert s["min_dir_setup_cycles"] >= 16  # DIR settles >= 1 us before the next STEP
    assert s["min_pulse_cycles"] >= 32  # STEP high >= 2 us (DRV8825 needs 1.9 us)
    # both moves started from rest without SET_CLOCK: each start is late against the chain
    assert st.missed == 0 and st.underruns == 2


def test_constant_rate_matches_command(raw, sim):
    raw.ok(P.req_enable(True))
    interval = 800  # 20 kHz
    raw.ok(P.req_set_clock(raw.status().clock + TICK // 10))  # start in 100 ms
    raw.ok(P.req_queue_step(P.DIR_POSITIVE, interval, 8000, 0))
    st = raw.wait_idle()
    s = sim.stats()
    span = s["last_step_cycle"] - s["first_step_cycle"]
    rate = (s["steps"] - 1) * TICK / span
    assert s["steps"] == 8000
    assert rate == pytest.approx(TICK / interval, rel=1e-4)
    # jitter: other interrupts can delay a step, never beyond the missed-deadline bound
    assert abs(s["min_interval_cycles"] - interval) <= P.MISS_TICKS
    assert st.missed == 0 and st.underruns == 0


# simavr delivers a compare match in the first ~256 ticks after a Timer1 wrap late, so the
# firmware programs such a step early and spins to its tick (stepgen.c, fire_time): those steps
# leave their ISR by another path and come 61 cycles earlier than the others (measured; both are
# within the 160-tick miss bound, see the test after this one).
WRAP_GUARD = 256
# The overflow (low word 0) and compare-B (0x8000) interrupts wake the main loop, whose pass
# holds interrupts off for short spans (clock reads, sg_kick): a step due within that pass can
# come a few cycles late (seen: 7). Steps timed exactly are kept this far after both.
MAIN_PASS = 1024


def _clear_of_wraps(tick: int) -> bool:
    low = tick & 0xFFFF
    return (WRAP_GUARD + MAIN_PASS <= low <= 0xFFFF - 64 and not -64 <= low - 0x8000 <= MAIN_PASS)


def test_interval_count_add_semantics(raw, sim):
    """Step i comes interval + i*add ticks after the previous: the span is a closed form.

    The line stays quiet during the move: a UART interrupt can hold the step interrupt
    off for up to ~32 cycles (the receive ISR's register saves before its sei), which
    moves a first or last edge. Measured with a status poll every millisecond through
    the move: 12 of 60 spans off by -1..+31 cycles; with a quiet line 80 of 80 exact. So
    the host waits on the harness's control channel (simulated cycles), not the UART.
    The first and last steps are placed clear of the timer wraps (above).
    """
    raw.ok(P.req_enable(True))
    interval, count, add = 4000, 200, -15
    expected = sum(interval + i * add for i in range(1, count)) + sum(interval + count * add + 10 * i for i in range(50))
    clock = raw.status().clock
    base = clock + TICK // 10
    while not (_clear_of_wraps(base + interval) and _clear_of_wraps(base + interval + expected)):
        base += 997
    raw.ok(P.req_set_clock(base & 0xFFFFFFFF))
    raw.ok(P.req_queue_step(P.DIR_POSITIVE, interval, count, add))
    raw.ok(P.req_queue_step(P.DIR_POSITIVE, interval + count * add, 50, 10))
    # the move starts base - clock ticks after the status above, which came before this cycle
    wait_cycles(sim, sim.stats()["cycle"] + (base - clock) + interval + expected + TICK // 1000)
    assert not raw.status().has(P.FLAG_MOVING)
    s = sim.stats()
    assert s["steps"] == count + 50
    assert s["last_step_cycle"] - s["first_step_cycle"] == expected
    assert abs(s["min_interval_cycles"] - (interval + (count - 1) * add)) <= P.MISS_TICKS


def test_a_step_just_after_a_timer_wrap_stays_within_the_miss_bound(raw, sim):
    raw.ok(P.req_enable(True))
    interval, count = 4000, 20
    for low in (100, 200):  # the first step this many ticks after a wrap: the early-and-spin path
        clock = raw.status().clock
        base = ((clock + TICK // 10) | 0xFFFF) + 1 + low - interval
        sim.mark()
        raw.ok(P.req_set_clock(base & 0xFFFFFFFF))
        raw.ok(P.req_queue_step(P.DIR_POSITIVE, interval, count, 0))
        wait_cycles(sim, sim.stats()["cycle"] + (base - clock) + interval * (count + 1) + TICK // 1000)
        st = raw.status()
        s = sim.stats()
        assert s["w_steps"] == count and st.missed == 0
        assert abs((s["w_last_cycle"] - s["w_first_cycle"]) - (count - 1) * interval) <= P.MISS_TICKS


def test_duplicate_frame_is_acked_again_not_executed_twice(raw, sim):
    raw.ok(P.req_enable(True))
    raw.seq = (raw.seq + 1) & 0xFF
    frame = P.encode_frame(raw.seq, P.req_queue_step(P.DIR_POSITIVE, 3200, 500, 0))
    raw.send_frame(frame)
    first = raw.wait_reply(raw.seq)
    raw.send_frame(frame)  # a host retransmission after a lost ack
    second = raw.wait_reply(raw.seq)
    assert first == second and first[0] == P.RSP_OK
    st = raw.wait_idle()
    assert st.position == 500 and sim.stats()["steps"] == 500


def test_bad_crc_is_nakked_and_not_executed(raw, sim):
    raw.ok(P.req_enable(True))
    raw.seq = (raw.seq + 1) & 0xFF
    frame = bytearray(P.encode_frame(raw.seq, P.req_queue_step(P.DIR_POSITIVE, 3200, 100, 0)))
    frame[-2] ^= 0x01  # CRC high byte
    raw.send_frame(bytes(frame))
    got = raw.frames(0.1)
    assert any(pl[0] == P.RSP_NAK for _, pl in got)
    assert not any(pl[0] == P.RSP_OK for _, pl in got)
    st = raw.status()
    assert st.position == 0 and st.rx_errors >= 1 and sim.stats()["steps"] == 0
    # line noise, then the sync byte a retransmitting host sends first: the next frame is understood
    raw.send_frame(b"\x99\x00\x7e")
    assert raw.status().position == 0


def test_refuses_motion_while_disabled_and_bad_arguments(raw, sim):
    code, _, _ = raw.request(P.req_queue_step(P.DIR_POSITIVE, 1600, 10, 0))
    assert code == P.RSP_ERR_STATE
    raw.ok(P.req_enable(True))
    assert raw.request(P.req_queue_step(P.DIR_POSITIVE, 10, 10, 0))[0] == P.RSP_ERR_ARG  # too fast
    assert raw.request(P.req_queue_step(P.DIR_POSITIVE, 1000, 100, -100))[0] == P.RSP_ERR_ARG  # goes negative
    assert raw.request(P.req_queue_step(P.DIR_POSITIVE, 1000, 0, 0))[0] == P.RSP_ERR_ARG
    assert raw.request(bytes((0x55,)))[0] == P.RSP_ERR_UNKNOWN
    assert raw.request(bytes((P.CMD_STATUS, 0)))[0] == P.RSP_ERR_LENGTH
    time.sleep(0.05)
    assert sim.stats()["steps"] == 0


def test_queue_space_is_reported_and_enforced(raw, sim):
    raw.ok(P.req_enable(True))
    raw.ok(P.req_set_clock(raw.status().clock + 2 * TICK))  # start in 2 s: nothing runs yet
    seg = (P.DIR_POSITIVE, 2000, 1, 0)
    free = []
    for _ in range(P.QUEUE_SIZE // P.SEGMENTS_PER_FRAME + 2):  # full frames of 6 segments
        code, _, data = raw.request(P.req_queue_steps([seg] * P.SEGMENTS_PER_FRAME))
        free.append(data[0] if code == P.RSP_OK else None)
        if code != P.RSP_OK:
            assert code == P.RSP_ERR_QUEUE_FULL
    # usable slots are QUEUE_SIZE - 1; the idle stepper applied the clock mark at once, and
    # after the first frame it takes one segment out of the queue to wait for its start tick
    usable, k = P.QUEUE_SIZE - 1, P.SEGMENTS_PER_FRAME
    held = usable + 1  # queue plus the segment in the step generator
    frames = held // k
    assert free == [usable - k] + [usable + 1 - k * (j + 2) for j in range(frames - 1)] + [None] * (len(free) - frames)
    if held % k == 0:  # full: even a single segment is refused
        assert raw.request(P.req_queue_step(*seg))[0] == P.RSP_ERR_QUEUE_FULL
    assert raw.status().queue_free == held % k
    st = raw.wait_idle(10)
    assert st.position == sim.stats()["steps"] == frames * k


def test_a_multi_segment_frame_is_checked_whole(raw, sim):
    raw.ok(P.req_enable(True))
    good, bad = (P.DIR_POSITIVE, 1600, 100, 0), (P.DIR_POSITIVE, 10, 10, 0)  # 10 ticks: too fast
    assert raw.request(P.req_queue_steps([good, good, bad]))[0] == P.RSP_ERR_ARG
    assert raw.request(P.req_queue_step(*good)[:-1])[0] == P.RSP_ERR_LENGTH  # not a whole segment
    assert raw.request(bytes((P.CMD_QUEUE_STEP,)))[0] == P.RSP_ERR_LENGTH
    time.sleep(0.05)
    assert sim.stats()["steps"] == 0 and raw.status().queue_free == P.QUEUE_SIZE - 1
    back = (P.DIR_NEGATIVE, 1600, 50, 0)
    raw.ok(P.req_queue_steps([good, good, back]))
    st = raw.wait_idle()
    s = sim.stats()
    assert st.position == s["position"] == 150 and s["steps"] == 250 and s["steps_neg"] == 50


def test_homing_on_the_index(raw, sim):
    raw.ok(P.req_enable(True))
    raw.ok(P.req_home(P.DIR_POSITIVE, 2000, 4000))
    st = raw.wait_idle()
    s = sim.stats()
    assert st.has(P.FLAG_HOMED) and not st.has(P.FLAG_HOME_FAILED)
    assert st.position == 0 and st.has(P.FLAG_INDEX)
    # the harness started the crank at 0.25 rev: 0.75 rev = 2400 microsteps to the index edge
    assert s["steps"] == 2400 and s["crank_rev"] == pytest.approx(1.0, abs=1e-9) and s["index_active"]


def test_homing_fails_without_a_sensor():
    require_toolchain()
    with StepperSim(index_width=0.0) as s:
        c = RawClient(s.port, sim=s)
        c.ok(P.req_connect(1))
        c.ok(P.req_enable(True))
        c.ok(P.req_home(P.DIR_POSITIVE, 200, 3000))
        st = c.wait_idle()
        assert st.has(P.FLAG_HOME_FAILED) and not st.has(P.FLAG_HOMED)
        assert s.stats()["steps"] == 3000
        c.close()


def test_emergency_stop_halts_at_once_and_disables(raw, sim):
    raw.ok(P.req_enable(True))
    raw.ok(P.req_queue_step(P.DIR_POSITIVE, 1600, 60000, 0))
    time.sleep(0.2)
    raw.ok(P.req_estop())
    s1 = sim.stats()
    time.sleep(0.2)
    s2 = sim.stats()
    st = raw.status()
    assert 1000 < s1["steps"] < 60000
    assert s2["steps"] == s1["steps"] and s2["ignored"] == s1["ignored"]
    assert s2["enabled"] is False
    assert st.has(P.FLAG_ESTOP) and not st.has(P.FLAG_ENABLED) and not st.has(P.FLAG_MOVING)
    assert st.position == s2["position"]
    raw.ok(P.req_enable(True))
    assert not raw.status().has(P.FLAG_ESTOP)


@pytest.mark.parametrize("timeout_ms", [500, 200])
def test_watchdog_stops_the_motor_when_the_host_falls_silent(raw, sim, timeout_ms):
    """The motor stops ``timeout_ms`` after the last byte from the host entered the UART (the
    harness's ``last_rx_cycle``), less than three step intervals late: the firmware counts from
    the frame's processing, after its last byte, and checks once per main-loop pass, which each
    step wakes (measured: 1742 cycles late, or one interval more, in 12 of 12 trials)."""
    interval = 1600  # 10 kHz
    raw.ok(P.req_set_watchdog(timeout_ms))  # the fixture's may be longer on a loaded machine
    raw.ok(P.req_enable(True))
    raw.ok(P.req_queue_step(P.DIR_POSITIVE, interval, 60000, 0))  # 6 s of motion
    time.sleep(0.1)
    raw.status()  # the last frame the host sends
    silent = sim.stats()["last_rx_cycle"]  # the cycle its last byte entered the UART
    # wait in simulated time, on the control channel: a starved harness cannot shorten it
    wait_cycles(sim, silent + (timeout_ms + 600) * TICK // 1000)
    s = sim.stats()
    assert s["last_rx_cycle"] == silent  # the line stayed silent
    stopped_after = (s["last_step_cycle"] - silent) / TICK
    assert s["steps"] < 60000
    assert 0 < stopped_after - timeout_ms / 1000 < 3 * interval / TICK
    assert s["enabled"] is False
    st = raw.status()
    assert st.has(P.FLAG_WATCHDOG) and not st.has(P.FLAG_ENABLED) and st.position == s["position"]
    raw.ok(P.req_enable(True))
    assert not raw.status().has(P.FLAG_WATCHDOG)


def test_reset_loses_the_session(raw, sim):
    raw.ok(P.req_enable(True))
    assert raw.request(P.req_status())[1] == 0x42
    sim.reset()
    time.sleep(0.1)
    code, session, data = raw.request(P.req_identify())
    assert session == 0 and P.parse_identify(data).frames == 1
    assert sim.stats()["enabled"] is False
    # the RESET command reboots through the AVR watchdog
    raw.ok(P.req_connect(7))
    raw.ok(P.req_reset())
    # simavr applies the shortened watchdog period only after the running one (250 ms)
    for _ in range(10):
        try:
            code, session, data = raw.request(P.req_identify(), timeout=0.1)
            break
        except AssertionError:
            continue
    assert session == 0 and P.parse_identify(data).reset_cause & 0x08  # WDRF


def test_the_harness_reports_the_scheduling_the_kernel_gave_it():
    """Stats ``sched`` against the kernel's own view of the harness's threads (/proc): SCHED_RR
    where the OS grants it, else the nice value, else as started; never RR when unthrottled."""
    import os

    require_toolchain()
    policy = {os.SCHED_OTHER: "other", os.SCHED_RR: "rr"}

    def kernel(pid):  # every thread's (policy, nice): uart_pty's thread must inherit it
        tasks = sorted(os.listdir(f"/proc/{pid}/task"))
        return {(policy.get(os.sched_getscheduler(int(t)), "?"), os.getpriority(os.PRIO_PROCESS, int(t)))
                for t in tasks}, len(tasks)

    for kw, allowed in (({}, ("rr", "nice", "normal")), ({"rt_priority": 0}, ("nice", "normal")),
                        ({"rt_priority": 0, "nice": 0}, ("normal",)), ({"speed": 0.0}, ("nice", "normal"))):
        with StepperSim(**kw) as s:
            st = s.stats()
            got, threads = kernel(s.pid)
            assert st["sched"] in allowed and threads >= 2
            want = {"rr": ("rr", 0), "nice": ("other", st["nice"]), "normal": ("other", os.getpriority(os.PRIO_PROCESS, 0))}
            assert got == {want[st["sched"]]}
            if st["sched"] == "rr":
                assert st["sched_priority"] == s.options["rt_priority"] == 5
            if st["sched"] == "nice":
                assert st["nice"] == -10
