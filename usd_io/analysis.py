"""The numbers behind `warpquat plot` and `warpquat report`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pxr import Tf, Usd, UsdSkel

import warpquat as wq
from warpquat import reference as R

from .errors import InputError, tf_reason
from .info import describe_track
from .reader import AnimationFile, read_animations, read_values
from .resample import output_sample_times


def angular_speed(q: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Angle between consecutive rotations over the time step: (F-1, ...) in rad/s."""
    return R.rotation_angle(q[:-1], q[1:]) / dt.reshape((-1,) + (1,) * (q.ndim - 2))


def angular_velocity(q: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """World-frame angular velocity vectors between consecutive rotations: (F-1, ..., 3) rad/s."""
    q = np.asarray(q, dtype=np.float64)
    rel = R.multiply(R.hemisphere(q[:-1], q[1:]), R.conjugate(q[:-1]))
    rel = R.hemisphere(np.array([0.0, 0.0, 0.0, 1.0]), R.normalize(rel))
    return 2.0 * R.log(rel)[..., :3] / dt.reshape((-1,) + (1,) * (q.ndim - 1))


@dataclass
class MethodSeries:
    method: str
    seconds: np.ndarray          # (F,)
    rotations: np.ndarray        # (F, 4) xyzw
    speed_seconds: np.ndarray    # (F-1,) midpoints
    speed_deg: np.ndarray        # (F-1,) deg/s


@dataclass
class JointSeries:
    file: str
    prim: str
    joint: str
    key_seconds: np.ndarray
    keys: np.ndarray             # (K, 4)
    key_speed_seconds: np.ndarray
    key_speed_deg: np.ndarray    # speed of the great arc between consecutive keys
    methods: list[MethodSeries] = field(default_factory=list)


def _pick_animation(anim_file: AnimationFile, joint: str):
    matches = [
        a for a in anim_file.animations if joint in a.joints or joint in [j.rsplit("/", 1)[-1] for j in a.joints]
    ]
    if not matches:
        names = sorted({j.rsplit("/", 1)[-1] for a in anim_file.animations for j in a.joints})
        shown = ", ".join(names[:12]) + (" ..." if len(names) > 12 else "")
        raise InputError(f"no joint {joint!r} in any SkelAnimation; joints: {shown}", file=anim_file.path)
    anim = matches[0]
    index = (
        anim.joints.index(joint) if joint in anim.joints else [j.rsplit("/", 1)[-1] for j in anim.joints].index(joint)
    )
    return anim, index


def joint_series(anim_file: AnimationFile, joint: str, *, methods=("slerp", "nlerp", "bezier"), fps=None,
                 device="cpu") -> JointSeries:
    """Keys and each method resampled at `fps` (default: 4x the stage's frame rate) for one joint.

    `joint` is a full joint path or its last element."""
    anim, j = _pick_animation(anim_file, joint)
    track = anim.tracks.get("rotations")
    if track is None or track.key_count == 0:
        raise InputError(f"joint {joint!r} has no rotation keys", file=anim_file.path, prim=anim.path)
    tcps = anim_file.time_codes_per_second
    fps = fps or 4 * anim_file.frames_per_second
    keys = track.values[:, j].astype(np.float64)
    key_s = track.times / tcps
    series = JointSeries(
        file=str(anim_file.path),
        prim=str(anim.path),
        joint=anim.joints[j],
        key_seconds=key_s,
        keys=keys,
        key_speed_seconds=(key_s[:-1] + key_s[1:]) / 2,
        key_speed_deg=np.degrees(angular_speed(keys, np.diff(key_s))),
    )
    times = output_sample_times(track.times[0], track.times[-1], tcps, fps)
    seconds = times / tcps
    for method in methods:
        q = wq.sample(track.values[:, j : j + 1], track.times, times, method=method, device=device)[:, 0].astype(
            np.float64
        )
        series.methods.append(MethodSeries(method=method, seconds=seconds, rotations=q,
                                           speed_seconds=(seconds[:-1] + seconds[1:]) / 2,
                                           speed_deg=np.degrees(angular_speed(q, np.diff(seconds)))))
    return series


def _usd_values(attr: Usd.Attribute, times, file) -> np.ndarray:
    """What USD shows for `attr` at `times`, (F, N, C) float64; a corrupt sample is an InputError."""
    rows = []
    for t, value in zip(times, read_values(attr, [float(t) for t in times], file)):
        if value is None:
            raise InputError("has no value", file=file, prim=attr.GetPrim().GetPath(), attribute=attr.GetName(),
                             time=float(t))
        rows.append(np.asarray(value, dtype=np.float64))
    return np.stack(rows)


def _output_animation(out_stage: Usd.Stage, anim, output_path):
    """OUTPUT's rotations attribute for the input's animation `anim`, checked to exist and
    to hold the same joints in the same order."""
    prim = out_stage.GetPrimAtPath(anim.path)
    if not prim or not prim.IsA(UsdSkel.Animation):
        what = f"a {prim.GetTypeName() or 'untyped prim'}" if prim else "nothing"
        raise InputError(f"OUTPUT has {what} there; the INPUT has a SkelAnimation, so nothing can be compared",
                         file=output_path, prim=anim.path)
    joints = [str(j) for j in (UsdSkel.Animation(prim).GetJointsAttr().Get() or [])]
    if joints != anim.joints:
        missing = [j for j in anim.joints if j not in joints]
        detail = (f"lacks {len(missing)} of the INPUT's joints (first: {missing[0]})" if missing
                  else f"has {len(joints)} joints in another order or with others added; the INPUT has "
                       f"{anim.joint_count}")
        raise InputError(detail, file=output_path, prim=anim.path, attribute="joints")
    attr = prim.GetAttribute("rotations")
    if not attr or not attr.HasValue():
        raise InputError("OUTPUT has no rotations; the INPUT has", file=output_path, prim=anim.path,
                         attribute="rotations")
    return attr


def compare(input_path, output_path) -> dict:
    """Per animation and joint: how far OUTPUT is from what USD shows for INPUT.

    max_sample_error_deg: the error of the resampled samples, the largest angle between
    OUTPUT's samples and what USD shows for INPUT at the same times (what a viewer would
    have shown);
    max_key_loss_deg: the loss of resampling at the input's keys, the largest angle
    between what USD shows for OUTPUT at INPUT's key times (between OUTPUT's samples) and
    the keys themselves: what the lower rate or another curve no longer shows;
    max_velocity_jump_deg_s: the largest change of OUTPUT's angular velocity across an
    input key (one-sided differences of its samples); plus info's counts for the input.
    Joints are sorted worst first. Every animation of INPUT with rotation keys must be in
    OUTPUT with the same joints and rotations, else InputError: nothing unchecked passes.
    """
    from .reader import open_stage

    src = read_animations(input_path)
    out_stage = open_stage(output_path)
    rows = []
    for anim in src.animations:
        track = anim.tracks.get("rotations")
        if track is None:
            continue
        out_attr = _output_animation(out_stage, anim, output_path)
        try:
            out_times = np.asarray(out_attr.GetTimeSamples(), dtype=np.float64)
        except Tf.ErrorException as exc:
            raise InputError(f"its time samples cannot be read (corrupt file?): {tf_reason(exc)}", file=output_path,
                             prim=anim.path, attribute="rotations") from None
        if out_times.size == 0:  # copied as a default (the input had one key): compare at the keys
            out_times = track.times
        in_attr = src.stage.GetPrimAtPath(anim.path).GetAttribute("rotations")
        got = _usd_values(out_attr, out_times, output_path)
        if got.shape[1] != anim.joint_count:
            raise InputError(f"has {got.shape[1]} entries; the INPUT has {anim.joint_count} joints", file=output_path,
                             prim=anim.path, attribute="rotations", time=float(out_times[0]))
        want = _usd_values(in_attr, out_times, input_path)
        error = R.rotation_angle(got, want).max(axis=0)
        loss = R.rotation_angle(_usd_values(out_attr, track.times, output_path), track.values).max(axis=0)
        jump = np.zeros(anim.joint_count)
        tcps = src.time_codes_per_second
        if out_times.size > 2:
            omega = angular_velocity(got, np.diff(out_times) / tcps)  # (F-1, J, 3), interval i = [t_i, t_i+1]
            for t in track.times[1:-1]:
                i = int(np.searchsorted(out_times, t))  # first sample at or after the key
                on_sample = i < out_times.size and np.isclose(out_times[i], t, rtol=0, atol=1e-9)
                before = i - 1 if on_sample else i - 2  # the last interval ending at or before the key
                if before >= 0 and i < omega.shape[0]:
                    jump = np.maximum(jump, np.linalg.norm(omega[i] - omega[before], axis=-1))
        for j, name in enumerate(anim.joints):
            rows.append({
                "prim": str(anim.path), "joint": name, "joint_index": j,
                "max_sample_error_deg": float(np.degrees(error[j])),
                "max_key_loss_deg": float(np.degrees(loss[j])),
                "max_velocity_jump_deg_s": float(np.degrees(jump[j])),
            })
    if not rows:
        raise InputError("has no SkelAnimation with rotation keys to compare", file=input_path)
    rows.sort(key=lambda r: (r["max_sample_error_deg"], r["max_key_loss_deg"]), reverse=True)
    info = {str(a.path): {k: v for k, v in describe_track(a.tracks["rotations"]).items()
                          if k in ("keys", "even", "min_step", "max_step", "sign_flips", "non_unit")}
            for a in src.animations if "rotations" in a.tracks}
    return {"input": str(input_path), "output": str(output_path), "animations": info, "joints": rows}
