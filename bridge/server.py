"""The bridge's one loop: simulate in (scaled) real time, serve every link, send what is due.

One thread does everything (Taichi kernels must be launched from one thread). Each tick
(``protocol.TICK``, 20 ms of wall time) it advances the boat to where the wall clock times
the speed-up says, sends due telemetry, then reads the sockets until the next tick, but
for at most ``INPUT_SHARE`` of the tick: a flood of packets fills the kernel's socket
buffers (and is dropped there) instead of stalling the simulation or the telemetry.
"""

from __future__ import annotations

import select
import signal
import time

from .protocol import TICK

INPUT_SHARE = 0.5
"""Largest share of each tick spent reading and handling input."""

SIM_SHARE = 0.6
"""Share of a tick the simulation may take; what does not fit is carried over (and beyond
MAX_CATCH_UP dropped), so telemetry keeps its rates at any --speedup."""

MAX_CATCH_UP = 0.25
"""Largest wall-clock lag (s) made up by running the simulation faster; beyond it the
simulation drops the time (and counts it) rather than falling ever further behind."""


class Server:
    def __init__(self, protocol, links, speedup: float = 1.0, clock=time.monotonic):
        self.protocol = protocol
        self.vehicle = protocol.vehicle
        self.links = links
        self.speedup = speedup
        self.clock = clock
        self.running = True
        self.stats = {"ticks": 0, "late_ticks": 0, "dropped_sim_s": 0.0, "steps": 0, "wall_s": 0.0}

    def stop(self, *_):
        self.running = False

    def run(self, duration: float | None = None) -> dict:
        """Serve until ``stop()``, a signal, or ``duration`` wall seconds. Returns the stats."""
        old = {}
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                old[sig] = signal.signal(sig, self.stop)
            except ValueError:  # not the main thread
                pass
        start = last = self.clock()
        next_tick = start
        debt = 0.0
        dt = self.vehicle.ens.dt
        try:
            while self.running:
                now = self.clock()
                if duration is not None and now - start >= duration:
                    break
                lag = (now - last) * self.speedup
                last = now
                debt += lag
                if debt > MAX_CATCH_UP * max(1.0, self.speedup):
                    self.stats["dropped_sim_s"] += debt - MAX_CATCH_UP * max(1.0, self.speedup)
                    debt = MAX_CATCH_UP * max(1.0, self.speedup)
                n = int(debt / dt + 1e-9)
                if n:
                    done = self.vehicle.step_to(self.vehicle.ens.t + n * dt + 1e-12, now,
                                                deadline=now + SIM_SHARE * TICK, clock=self.clock)
                    self.stats["steps"] += done
                    debt -= done * dt
                else:
                    self.vehicle.control(now)
                self.protocol.tick(now)
                for link in self.links:
                    link.flush(now)
                self.stats["ticks"] += 1
                next_tick += TICK
                after = self.clock()
                if next_tick < after:
                    self.stats["late_ticks"] += 1
                    next_tick = after + TICK * 0.5
                self._serve_io(after, next_tick)
        finally:
            for sig, handler in old.items():
                signal.signal(sig, handler)
            self.stats["wall_s"] = self.clock() - start
        return self.stats

    def _serve_io(self, begin: float, until: float) -> None:
        budget_end = begin + INPUT_SHARE * (until - begin)
        while True:
            now = self.clock()
            if now >= until:
                return
            socks = [s for link in self.links for s in link.sockets()]
            reading = now < budget_end
            timeout = (budget_end if reading else until) - now
            if not reading:
                time.sleep(max(0.0, timeout))
                continue
            try:
                ready, _, _ = select.select(socks, [], [], max(0.0, timeout))
            except (OSError, ValueError):
                ready = []
            if not ready:
                continue
            owner = {s: link for link in self.links for s in link.sockets()}
            for sock in ready:
                link = owner.get(sock)
                if link is not None:
                    link.on_readable(sock, self.clock(), budget_end, self.clock)
                if self.clock() >= budget_end:
                    break
