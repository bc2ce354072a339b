"""When the run writes its output frames: at the steps nearest to the times k T / n_frames,
k = 0 … n_frames (T the end time), whatever the step size does on the way."""

from __future__ import annotations

import time


class FrameSchedule:
    """The frame times of a run and the frame writer (``writer(solver, t)``, collective; None
    or ``n_frames`` 0: no frames); ``output_time``: the wall-clock seconds spent writing."""

    def __init__(self, writer, n_frames: int, end_time: float):
        self.writer = writer
        self.times = ([k * end_time / n_frames for k in range(n_frames + 1)]
                      if writer is not None and n_frames > 0 else [])
        self.next = 0
        self.output_time = 0.0

    def start(self, solver, write: bool) -> None:
        """The frames up to the solver's time count as written; ``write``: write the one at
        that time now (a run from the start; a restart has written them)."""
        self.next = sum(1 for t in self.times if t <= solver.time + 0.5 * solver.dt)
        if self.times and write:
            self.write(solver)

    def write(self, solver) -> None:
        t0 = time.perf_counter()
        self.writer(solver, solver.time)
        self.output_time += time.perf_counter() - t0

    def maybe_write(self, solver) -> None:
        """After a step: the frame whose time is within half a step, if any."""
        times, half = self.times, 0.5 * solver.dt
        if self.next < len(times) and solver.time >= times[self.next] - half:
            self.write(solver)
            while self.next < len(times) and times[self.next] <= solver.time + half:
                self.next += 1
