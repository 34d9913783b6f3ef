"""The Protocol 2.0 bus logic of one or more simulated servos. No I/O.

``DxlBus.handle(packet, t)`` takes a decoded instruction packet arriving at time ``t``
(s) and returns the status packets the servos send, in bus order, each with the
servo's return delay (s). Broadcast rules: ID 254 gets no status except for PING
(every servo answers, in ID order) and SYNC/BULK READ (the listed servos answer in
list order). Status Return Level 0 answers PING only, 1 also READ, 2 everything.
"""

from __future__ import annotations

from mechhw.drivers.dynamixel import protocol as P
from mechhw.drivers.sim.servo import ServoSim

Reply = tuple[float, bytes]  # (return delay s, status packet bytes)


class DxlBus:
    def __init__(self, servos: list[ServoSim], baud: int = 1_000_000):
        self.servos = list(servos)
        self.baud = baud

    def by_id(self, dxl_id: int) -> ServoSim | None:
        for s in self.servos:
            if s.dxl_id == dxl_id and s.baud == self.baud:
                return s
        return None

    def listening(self) -> list[ServoSim]:
        """Servos whose baud matches the bus (others cannot decode the bytes)."""
        return sorted((s for s in self.servos if s.baud == self.baud), key=lambda s: s.dxl_id)

    def advance(self, t: float) -> None:
        for s in self.servos:
            s.advance(t)

    # ----- dispatch -----------------------------------------------------------------------
    def handle(self, pkt: P.Packet, t: float) -> list[Reply]:
        if pkt.inst == P.STATUS:
            return []  # our own echo or another device's status: ignore
        if pkt.dxl_id == P.BROADCAST_ID:
            return self._broadcast(pkt, t)
        s = self.by_id(pkt.dxl_id)
        if s is None:
            return []
        if not pkt.crc_ok:
            return self._status(s, P.ERR_CRC, inst=P.WRITE)
        s.touch(t)
        return self._unicast(s, pkt, t)

    def _status(self, s: ServoSim, err: int, data: bytes = b"", inst: int = P.WRITE) -> list[Reply]:
        level = s.get("Status Return Level")
        if inst != P.PING and (level == 0 or (level == 1 and inst != P.READ)):
            return []
        return [(s.return_delay_s, P.build_status(s.dxl_id, s.error_byte(err), data))]

    def _unicast(self, s: ServoSim, pkt: P.Packet, t: float) -> list[Reply]:
        inst, prm = pkt.inst, pkt.params
        if inst == P.PING:
            if prm:
                return self._status(s, P.ERR_DATA_LENGTH, inst=P.PING)
            return self._status(s, 0, P.u16(s.model.number) + bytes([s.model.firmware]), inst=P.PING)
        if inst == P.READ:
            if len(prm) != 4:
                return self._status(s, P.ERR_DATA_LENGTH, inst=P.READ)
            addr, n = int.from_bytes(prm[0:2], "little"), int.from_bytes(prm[2:4], "little")
            err, data = s.read(addr, n)
            return self._status(s, err, data, inst=P.READ)
        if inst in (P.WRITE, P.REG_WRITE):
            if len(prm) < 3:
                return self._status(s, P.ERR_DATA_LENGTH)
            addr = int.from_bytes(prm[0:2], "little")
            err = s.write(addr, prm[2:], t) if inst == P.WRITE else s.reg_write(addr, prm[2:])
            return self._status(s, err)
        if inst == P.ACTION:
            return self._status(s, s.action(t))
        if inst == P.REBOOT:
            out = self._status(s, 0)  # the servo answers, then restarts
            s.reboot(t)
            return out
        if inst == P.FACTORY_RESET:
            if len(prm) != 1:
                return self._status(s, P.ERR_DATA_LENGTH)
            err = s.check_factory_reset(prm[0])
            out = self._status(s, err)  # answered with the old ID, then reset
            if not err:
                s.factory_reset(prm[0], t)
            return out
        return self._status(s, P.ERR_INSTRUCTION)

    def _broadcast(self, pkt: P.Packet, t: float) -> list[Reply]:
        if not pkt.crc_ok:
            return []
        inst, prm = pkt.inst, pkt.params
        servos = self.listening()
        out: list[Reply] = []
        if inst == P.PING:
            for s in servos:
                s.touch(t)
                out += self._status(s, 0, P.u16(s.model.number) + bytes([s.model.firmware]), inst=P.PING)
        elif inst in (P.WRITE, P.REG_WRITE, P.ACTION, P.REBOOT, P.FACTORY_RESET):
            for s in servos:
                s.touch(t)
                self._unicast(s, pkt, t)  # executed, status suppressed
        elif inst == P.SYNC_WRITE and len(prm) >= 4:
            addr, n = int.from_bytes(prm[0:2], "little"), int.from_bytes(prm[2:4], "little")
            body = prm[4:]
            for k in range(0, len(body) - n, n + 1):
                s = self.by_id(body[k])
                if s is not None:
                    s.touch(t)
                    s.write(addr, body[k + 1: k + 1 + n], t)
        elif inst == P.BULK_WRITE:
            k = 0
            while k + 5 <= len(prm):
                dxl_id = prm[k]
                addr, n = int.from_bytes(prm[k + 1: k + 3], "little"), int.from_bytes(prm[k + 3: k + 5], "little")
                s = self.by_id(dxl_id)
                if s is not None:
                    s.touch(t)
                    s.write(addr, prm[k + 5: k + 5 + n], t)
                k += 5 + n
        elif inst == P.SYNC_READ and len(prm) >= 4:
            addr, n = int.from_bytes(prm[0:2], "little"), int.from_bytes(prm[2:4], "little")
            for dxl_id in prm[4:]:
                s = self.by_id(dxl_id)
                if s is not None:
                    s.touch(t)
                    err, data = s.read(addr, n)
                    out += self._status(s, err, data, inst=P.READ)
        elif inst == P.BULK_READ:
            for k in range(0, len(prm) - 4, 5):
                s = self.by_id(prm[k])
                if s is not None:
                    addr, n = int.from_bytes(prm[k + 1: k + 3], "little"), int.from_bytes(prm[k + 3: k + 5], "little")
                    s.touch(t)
                    err, data = s.read(addr, n)
                    out += self._status(s, err, data, inst=P.READ)
        # unknown broadcast instructions: nobody answers (a status would collide)
        return out
