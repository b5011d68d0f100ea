"""`warpquat plot`: quaternion components and angular speed over time, per joint."""

from __future__ import annotations

from pathlib import Path

from .analysis import JointSeries

COMPONENTS = ("x", "y", "z", "w")
COMPONENT_COLORS = ("tab:red", "tab:green", "tab:blue", "black")
METHOD_STYLES = {"held": ":", "lerp": "-.", "nlerp": "--", "slerp": "-", "bezier": "-"}


def figure(series: list[JointSeries]):
    """A matplotlib Figure: one row per joint, components left, angular speed right."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 3.6 * len(series)), layout="constrained")
    axes = fig.subplots(len(series), 2, squeeze=False)
    for row, s in zip(axes, series):
        comp, speed = row
        short = s.joint.rsplit("/", 1)[-1]
        for c, (name, color) in enumerate(zip(COMPONENTS, COMPONENT_COLORS)):
            comp.plot(s.key_seconds, s.keys[:, c], "o", color=color, ms=4, label=f"keys {name}")
            for m in s.methods:
                comp.plot(m.seconds, m.rotations[:, c], METHOD_STYLES.get(m.method, "-"), color=color, lw=1,
                          alpha=0.9 if m.method != "bezier" else 0.6, label=f"{m.method} {name}")
        comp.set_title(f"{short}: quaternion components (x, y, z, w)")
        comp.set_xlabel("time (s)")
        comp.set_ylabel("component")
        comp.legend(fontsize=6, ncol=4, loc="best")
        comp.grid(alpha=0.3)
        speed.plot(s.key_speed_seconds, s.key_speed_deg, "o", color="gray", ms=4, label="keys (great-arc speed)")
        for m in s.methods:
            speed.plot(m.speed_seconds, m.speed_deg, METHOD_STYLES.get(m.method, "-"), lw=1.2, label=m.method)
        speed.set_title(f"{short}: angular speed")
        speed.set_xlabel("time (s)")
        speed.set_ylabel("angular speed (deg/s)")
        speed.legend(fontsize=7, loc="best")
        speed.grid(alpha=0.3)
    first = series[0]
    joints = ", ".join(s.joint.rsplit("/", 1)[-1] for s in series)
    fig.suptitle(f"{Path(first.file).name}, {first.prim}: {joints}")
    return fig


def save(series: list[JointSeries], path) -> Path:
    """PNG or SVG by extension, written atomically."""
    from .tempfiles import atomic_file

    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ("png", "svg"):
        raise ValueError(f"{path}: plot output must end in .png or .svg")
    fig = figure(series)
    with atomic_file(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=110)
    return path
