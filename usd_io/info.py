"""What `warpquat info` reports about a file's animations."""

from __future__ import annotations

import numpy as np

from warpquat import reference as R

from .reader import AnimationFile, Track, rest_pose_warning


def _spacing(times: np.ndarray) -> dict:
    if times.size < 2:
        return {"even": True, "min_step": None, "max_step": None}
    steps = np.diff(times)
    even = bool(np.allclose(steps, steps[0], rtol=1e-6, atol=1e-9))
    return {"even": even, "min_step": float(steps.min()), "max_step": float(steps.max())}


def describe_track(track: Track) -> dict:
    row = {
        "attribute": track.name,
        "type": str(track.type_name),
        "keys": track.key_count,
        "first_time": float(track.times[0]),
        "last_time": float(track.times[-1]),
        **_spacing(track.times),
    }
    if track.name == "rotations":
        step = R.rotation_angle(track.values[:-1], track.values[1:]) if track.key_count > 1 else np.zeros(1)
        row.update(sign_flips=track.sign_flips, non_unit=track.non_unit,
                   largest_step_deg=float(np.degrees(step.max())) if step.size else 0.0)
    return row


def describe_file(anim_file: AnimationFile) -> dict:
    """A JSON-ready summary: stage timing, and per animation its joints and attributes."""
    return {
        "file": str(anim_file.path),
        "timeCodesPerSecond": anim_file.time_codes_per_second,
        "framesPerSecond": anim_file.frames_per_second,
        "startTimeCode": anim_file.start_time_code,
        "endTimeCode": anim_file.end_time_code,
        "animations": [
            {
                "prim": str(a.path),
                "joints": a.joint_count,
                "blend_shapes": len(a.blend_shapes),
                "attributes": [describe_track(t) for t in a.tracks.values()],
                "missing_for_pose": list(a.missing_for_pose),
                "rest_pose_warning": rest_pose_warning(a),
            }
            for a in anim_file.animations
        ],
    }


def format_table(summary: dict) -> str:
    lines = [
        f"{summary['file']}: timeCodesPerSecond {summary['timeCodesPerSecond']:g}, "
        f"framesPerSecond {summary['framesPerSecond']:g}, "
        f"time codes {summary['startTimeCode']:g}..{summary['endTimeCode']:g}"
    ]
    header = (f"  {'attribute':18s} {'keys':>6s} {'range':>17s} {'spacing':>20s} {'flips':>6s} {'non-unit':>8s} "
              f"{'max step':>9s}")
    for anim in summary["animations"]:
        lines.append(
            f"{anim['prim']}: {anim['joints']} joints"
            + (f", {anim['blend_shapes']} blend shapes" if anim["blend_shapes"] else "")
        )
        lines.append(header)
        for row in anim["attributes"]:
            span = f"{row['first_time']:g}..{row['last_time']:g}"
            if row["min_step"] is None:
                spacing = "-"
            elif row["even"]:
                spacing = f"even {row['min_step']:g}"
            else:
                spacing = f"uneven {row['min_step']:g}..{row['max_step']:g}"
            flips = str(row.get("sign_flips", "")) if "sign_flips" in row else ""
            non_unit = str(row.get("non_unit", "")) if "non_unit" in row else ""
            step = f"{row['largest_step_deg']:.1f} deg" if "largest_step_deg" in row else ""
            lines.append(
                f"  {row['attribute']:18s} {row['keys']:>6d} {span:>17s} {spacing:>20s} {flips:>6s} "
                f"{non_unit:>8s} {step:>9s}"
            )
        if not anim["attributes"]:
            lines.append("  (no time-sampled attributes)")
        if anim["rest_pose_warning"]:
            lines.append(f"  warning: {anim['rest_pose_warning']}")
    return "\n".join(lines)
