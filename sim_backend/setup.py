"""Configure a simulated pod's world from plain data (what a scenario asks for).

The CLI passes the scenario as a dict through the board loader; nothing here knows the
firmware's scenario types.
"""

from __future__ import annotations

from typing import Any

from sim_backend.battery.install import install_packs


def configure_world(pod: Any, cfg: dict[str, Any]) -> dict[str, Any]:
    """Track, pod constants, packs and (when present) the simulated peers."""
    w = pod.world
    track = cfg.get("track", {})
    w.track.length_m = float(track.get("length_m", w.track.length_m))
    w.track.strip_spacing_m = float(track.get("strip_spacing_m", w.track.strip_spacing_m))
    podcfg = cfg.get("pod", {})
    w.pod.wheel_radius_m = float(podcfg.get("wheel_radius_m", w.pod.wheel_radius_m))
    parts: dict[str, Any] = {}
    packs = cfg.get("packs", {})
    parts.update(install_packs(pod, **packs))
    try:
        from sim_backend.peers import install_peers
    except ImportError:  # peers not in this build
        return parts
    peer_cfg = {k: v for k, v in cfg.items() if k not in ("track", "pod", "profile", "packs")}
    parts.update(install_peers(pod, peer_cfg))
    return parts
