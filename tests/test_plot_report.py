"""`warpquat plot` and `warpquat report`: the numbers behind the pictures, and the pictures."""

import json

import numpy as np
import pytest

import usd_io
from usd_io import analysis, cli, plot
from warpquat import reference as R

from .conftest import random_unit_quats, shared_file
from .usd_helpers import usd_values, write_animation

pytest.importorskip("matplotlib")


def test_plotted_speeds_equal_an_independent_computation():
    src = shared_file("usd", "skel_skinning_uneven.usda")
    series = analysis.joint_series(usd_io.read_animations(src), "joint2", methods=["slerp", "nlerp", "bezier"], fps=96)
    assert series.joint == "joint1/joint2"
    # keys straight from USD, times in seconds from the stage's own rate
    key_codes = np.array([1.0, 30.0, 60.0, 90.0, 120.0])
    keys = usd_values(src, "/Root/Skeleton/Animation", "rotations", key_codes)[:, 1]
    np.testing.assert_allclose(series.key_seconds, key_codes / 24.0)
    for m in series.methods:
        # speed from the axis-angle of each step, a different formula from the code's
        rel = R.multiply(R.conjugate(m.rotations[:-1]), m.rotations[1:])
        _, step = R.to_axis_angle(R.hemisphere(np.array([0, 0, 0, 1.0]), R.normalize(rel)))
        expected = np.degrees(step / np.diff(m.seconds))
        np.testing.assert_allclose(m.speed_deg, expected, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(m.seconds, 1 / 24 + np.arange(m.seconds.size) / 96.0, atol=1e-12)
    slerp = series.methods[0]
    # slerp: constant speed within each interval, equal to the keys' great-arc speed
    for k in range(4):
        inside = (slerp.speed_seconds > series.key_seconds[k] + 0.02) & (
            slerp.speed_seconds < series.key_seconds[k + 1] - 0.02
        )
        arc = np.degrees(R.rotation_angle(keys[k], keys[k + 1])) / (series.key_seconds[k + 1] - series.key_seconds[k])
        np.testing.assert_allclose(slerp.speed_deg[inside], arc, rtol=1e-4)
        np.testing.assert_allclose(series.key_speed_deg[k], arc, rtol=1e-9)


def test_figure_has_the_expected_panels_and_lines(tmp_path):
    src = shared_file("usd", "CesiumMan.usdz")
    anim_file = usd_io.read_animations(src)
    series = [
        analysis.joint_series(anim_file, j, methods=["slerp", "bezier"])
        for j in ("Skeleton_torso_joint_2", "Skeleton_arm_joint_L__3_")
    ]
    fig = plot.figure(series)
    axes = fig.get_axes()
    assert len(axes) == 4
    comp, speed = axes[0], axes[1]
    assert comp.get_xlabel() == "time (s)" and speed.get_ylabel() == "angular speed (deg/s)"
    assert "Skeleton_torso_joint_2" in comp.get_title() and "CesiumMan.usdz" in fig.get_suptitle()
    assert len(comp.get_lines()) == 4 * (1 + 2)  # keys + two methods, for x, y, z, w
    labels = [line.get_label() for line in speed.get_lines()]
    assert labels == ["keys (great-arc speed)", "slerp", "bezier"]
    np.testing.assert_allclose(speed.get_lines()[1].get_ydata(), series[0].methods[0].speed_deg)
    for name in ("out.png", "out.svg"):
        assert cli.main(["plot", str(src), "--joint", "Skeleton_torso_joint_2", "--methods", "slerp,nlerp", "-o",
                         str(tmp_path / name)]) == 0
    assert (tmp_path / "out.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<svg" in (tmp_path / "out.svg").read_text()[:500]


def test_plot_errors(tmp_path, capsys):
    src = shared_file("usd", "skinned_arm.usda")
    # the animation drives only the elbow of the skeleton's three joints
    assert cli.main(["plot", str(src), "--joint", "Hand", "-o", str(tmp_path / "a.png")]) == 1
    assert "no joint 'Hand' in any SkelAnimation; joints: Elbow" in capsys.readouterr().err
    assert cli.main(["plot", str(src), "--joint", "Elbow", "--methods", "cubic", "-o", str(tmp_path / "a.png")]) == 2
    assert "'cubic' is not one of" in capsys.readouterr().err
    assert cli.main(["plot", str(src), "--joint", "Elbow", "-o", str(tmp_path / "a.jpg")]) == 2
    # a folder that does not exist is named before any work, with no traceback
    assert cli.main(["plot", str(src), "--joint", "Elbow", "-o", str(tmp_path / "no" / "a.png")]) == 1
    err = capsys.readouterr().err
    assert f"directory {tmp_path / 'no'} does not exist" in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


def test_report_angles_equal_a_direct_computation(tmp_path, rng, capsys):
    keys = random_unit_quats(rng, (7, 5), np.float32)
    key_times = np.array([0.0, 3.0, 5.0, 11.0, 12.0, 20.0, 24.0])
    src = write_animation(tmp_path / "in.usda", keys, key_times)
    out = tmp_path / "out.usda"
    assert cli.main(["resample", str(src), str(out), "--fps", "10", "--method", "bezier", "-q", "--device", "cpu"]) == 0
    capsys.readouterr()
    assert cli.main(["report", str(src), str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    out_times = usd_io.output_sample_times(0, 24, 24, 10)  # 24 is on the 2.4-code grid
    got = usd_values(out, "/Root/Skel/Anim", "rotations", out_times)
    want = usd_values(src, "/Root/Skel/Anim", "rotations", out_times)  # what USD shows for the input
    direct = np.degrees(R.rotation_angle(got, want).max(axis=0))
    at_keys = np.degrees(R.rotation_angle(usd_values(out, "/Root/Skel/Anim", "rotations", key_times), keys).max(axis=0))
    rows = {r["joint_index"]: r for r in result["joints"]}
    for j in range(5):
        assert rows[j]["max_sample_error_deg"] == pytest.approx(direct[j], rel=1e-9, abs=1e-12)
        assert rows[j]["max_key_loss_deg"] == pytest.approx(at_keys[j], rel=1e-9, abs=1e-12)
    worst = [r["max_sample_error_deg"] for r in result["joints"]]
    assert worst == sorted(worst, reverse=True) and worst[0] > 1.0  # bezier differs from USD's slerp
    assert result["animations"]["/Root/Skel/Anim"]["even"] is False
    # gating: exit 3 above the threshold, 0 under it
    assert cli.main(["report", str(src), str(out), "--max-angle", str(worst[0] / 2)]) == 3
    assert cli.main(["report", str(src), str(out), "--max-angle", str(worst[0] * 2)]) == 0


def test_report_velocity_jump_is_small_for_bezier_and_large_for_slerp(tmp_path, rng, capsys):
    keys = R.normalize(np.cumsum(random_unit_quats(rng, (8, 3)) * 0.4, axis=0)).astype(np.float32)
    src = write_animation(tmp_path / "in.usda", keys, np.arange(8.0) * 6)
    jumps = {}
    for method in ("slerp", "bezier"):
        out = tmp_path / f"{method}.usda"
        assert (
            cli.main(["resample", str(src), str(out), "--fps", "240", "--method", method, "-q", "--device", "cpu"]) == 0
        )
        capsys.readouterr()
        assert cli.main(["report", str(src), str(out), "--json"]) == 0
        jumps[method] = max(r["max_velocity_jump_deg_s"] for r in json.loads(capsys.readouterr().out)["joints"])
    assert jumps["bezier"] < 0.1 * jumps["slerp"]
