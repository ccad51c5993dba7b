"""Telemetry of one sim run: truth against estimates, sampled on the simulated clock."""

from __future__ import annotations

from typing import Any


class Telemetry:
    """Truth against estimates, sampled every 10 ms of simulated time (the CLI sees both)."""

    FIELDS = ("t_s", "x_true_m", "v_true_mps", "a_true_mps2", "x_est_m", "v_est_mps",
              "a_est_mps2", "x_paper_m", "v_paper_mps", "a_paper_mps2", "state")

    def __init__(self, asm: Any) -> None:
        self.asm = asm
        self.nodes = {n.name: n for n in asm.nodes}
        self.rows: list[tuple[float, ...]] = []
        self._next = 0
        self._next_soc = 0
        self.soc_sq_sum = 0.0
        self.soc_n = 0
        self.soc_max_err = 0.0

    def _sample_soc(self, t_ns: int) -> None:
        if t_ns < self._next_soc:
            return
        self._next_soc = t_ns + 1_000_000_000
        power = self.nodes.get("power")
        pack = self.asm.sim.world.parts.get("pack_hv")
        if power is None or pack is None or not getattr(power, "soc_initialised", False):
            return
        import numpy as np

        err = (np.asarray(power.soc_filter.soc) - pack.pack.true_soc()) * 100.0
        self.soc_sq_sum += float(np.sum(err * err))
        self.soc_n += err.size
        self.soc_max_err = max(self.soc_max_err, float(np.max(np.abs(err))))

    def soc(self) -> dict[str, float]:
        if not self.soc_n:
            return {}
        return {"rmse_pct": round((self.soc_sq_sum / self.soc_n) ** 0.5, 4),
                "max_error_pct": round(self.soc_max_err, 4)}

    def sample(self, t_ns: int) -> None:
        self._sample_soc(t_ns)
        if t_ns < self._next:
            return
        self._next = t_ns + 10_000_000
        pod = self.asm.sim.world.pod
        nav = self.nodes.get("nav")
        est = getattr(nav, "estimate", None)
        pap = getattr(nav, "paper_estimate", None)
        veh = self.nodes.get("vehicle")
        state = int(veh.sm.state) if veh is not None and hasattr(veh, "sm") else -1
        nan = float("nan")
        self.rows.append((
            t_ns * 1e-9, pod.position_m, pod.velocity_mps, pod.accel_mps2,
            est.position_m if est else nan, est.velocity_mps if est else nan,
            est.accel_mps2 if est else nan, pap.position_m if pap else nan,
            pap.velocity_mps if pap else nan, pap.accel_mps2 if pap else nan, state))

    def estimation(self) -> dict[str, Any]:
        import numpy as np

        if not self.rows:
            return {}
        a = np.asarray(self.rows, dtype=float)
        ok = ~np.isnan(a[:, 4])
        if not ok.any():
            return {}
        dx, dv, da = (a[ok, 4] - a[ok, 1]), (a[ok, 5] - a[ok, 2]), (a[ok, 6] - a[ok, 3])

        def rms(x):
            return round(float(np.sqrt(np.mean(x * x))), 4)

        pok = ~np.isnan(a[:, 7])
        out = {"position_rmse_m": rms(dx), "velocity_rmse_mps": rms(dv),
               "acceleration_rmse_mps2": rms(da),
               "max_position_error_m": round(float(np.max(np.abs(dx))), 4)}
        if pok.any():
            out["paper_method"] = {
                "position_rmse_m": rms(a[pok, 7] - a[pok, 1]),
                "velocity_rmse_mps": rms(a[pok, 8] - a[pok, 2]),
                "acceleration_rmse_mps2": rms(a[pok, 9] - a[pok, 3])}
        return out
