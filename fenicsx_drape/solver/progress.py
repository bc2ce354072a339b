"""What the run tells while it runs: the step it takes (and what limits it) at the start, and
every ``solver.progress_interval`` seconds of wall time the step reached, the time, the share
done, the estimated time left and the kinetic over the internal energy K/U."""

from __future__ import annotations

import time

#: steps between two looks at the clock
CLOCK_STEPS = 64


def log_time_step(log, dt: float, info: dict, end_time: float) -> None:
    """The step of the run, its critical step and what limits it."""
    log(f"time step {dt:.4g} s ({info['steps']} steps to {end_time:g} s; "
        f"critical {info['critical']:.4g} s, limited by {info['limited_by']}; "
        f"wave-speed estimate {info['wave_speed_estimate']:.4g} s)")
    if info.get("bending_critical") is not None:
        log(f"stable steps: membrane {info['membrane_critical']:.4g} s, "
            f"bending {info['bending_critical']:.4g} s -> limited by {info['limited_by']}")


class Progress:
    """The progress line, at most every ``interval`` seconds (0: never)."""

    def __init__(self, log, interval: float):
        self.log, self.interval = log, interval
        self.start = time.perf_counter()
        self.last = self.start

    def maybe_log(self, solver, history) -> None:
        """After a step: the progress line when it is due (``history``: solver.history.History)."""
        if not self.interval or solver.step % CLOCK_STEPS:
            return
        now = time.perf_counter()
        if now - self.last <= self.interval:
            return
        self.last = now
        elapsed = now - self.start
        steps = solver.dt_info["steps"]
        e = history.last_energies(solver)
        frac = solver.step / steps
        eta = elapsed * (1 - frac) / max(frac, 1e-12)
        # no internal energy yet (a ply still falling or moved rigidly): K/U says nothing
        ratio = (f"{100 * e['kinetic'] / e['internal']:.2f} %" if e["internal"] > 0
                 else "n/a (U = 0)")
        self.log(f"step {solver.step}/{steps}  t = {solver.time:.5g} s  {100 * frac:.0f} %  "
                 f"ETA {eta:.0f} s  K/U = {ratio}", flush=True)
