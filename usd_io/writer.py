"""Writing resampled animations: the input stage's root layer, with only the resampled
attributes' time samples replaced and framesPerSecond updated; atomic, never in place
unless asked."""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pxr import Sdf, Tf, Usd, UsdUtils, Vt

from .errors import OutputError, write_failure
from .quiet import quiet_stderr
from .reader import USD_EXTENSIONS, AnimationFile
from .resample import ResampledAnimation
from .tempfiles import make_temp_dir

# type name -> (Vt array class, NumPy dtype of its memory, element shape)
_VT_ARRAY = {
    "quatf[]": (Vt.QuatfArray, np.float32, (4,)),
    "quath[]": (Vt.QuathArray, np.float16, (4,)),
    "quatd[]": (Vt.QuatdArray, np.float64, (4,)),
    "float3[]": (Vt.Vec3fArray, np.float32, (3,)),
    "half3[]": (Vt.Vec3hArray, np.float16, (3,)),
    "double3[]": (Vt.Vec3dArray, np.float64, (3,)),
    "float[]": (Vt.FloatArray, np.float32, ()),
}


def check_output(input_path, output_path, *, in_place: bool = False, overwrite: bool = True) -> Path:
    """Refuse, before any work, an output that cannot or must not be written."""
    src, dst = Path(input_path), Path(output_path)
    if dst.suffix.lower() not in USD_EXTENSIONS:
        raise OutputError(f"{dst}: output must end in one of {', '.join(USD_EXTENSIONS)}")
    if dst.exists() and src.exists() and os.path.samefile(src, dst) and not in_place:
        raise OutputError(f"{dst}: OUTPUT is the INPUT; pass in_place=True to overwrite it")
    if dst.is_dir():
        raise OutputError(f"{dst}: is a directory")
    if dst.exists() and not overwrite:
        raise OutputError(f"{dst}: exists")
    parent = dst.parent if str(dst.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{dst}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{dst}: directory {parent} is not writable")
    return dst


def reanchor_asset_paths(layer: Sdf.Layer, source: Path, dst_dir: Path) -> None:
    """Relative asset paths (sublayers, references, textures) keep pointing at the same files
    from the output's directory; files inside a .usdz source become package paths into it."""
    src_dir = source.parent
    in_package = source.suffix.lower() == ".usdz"
    if not in_package and os.path.realpath(src_dir) == os.path.realpath(dst_dir):  # realpath: a third of resolve()'s
        return

    def fix(asset: str) -> str:
        if not asset or os.path.isabs(asset) or "://" in asset or "[" in asset:
            return asset
        if in_package:
            return f"{os.path.relpath(source.resolve(), dst_dir.resolve())}[{asset}]"
        if not (src_dir / asset).exists():
            return asset  # a search path or a missing file: leave it for the resolver
        return os.path.relpath((src_dir / asset).resolve(), dst_dir.resolve())

    UsdUtils.ModifyAssetPaths(layer, fix)


def copy_root_layer(anim_file: AnimationFile, fmt: str) -> Sdf.Layer:
    """An anonymous copy of the input's root layer, to edit and export."""
    layer = Sdf.Layer.CreateAnonymous(f"warpquat.{fmt}")
    layer.TransferContent(anim_file.stage.GetRootLayer())
    return layer


def ensure_attribute_specs(layer: Sdf.Layer, prim_path: Sdf.Path, type_names: dict) -> Sdf.PrimSpec:
    """The prim's spec (an over where the animation is authored in another layer) and a
    spec for each of `type_names` (attribute name -> Sdf.ValueTypeName or its name, as
    "quatf[]"); returns the prim spec."""
    prim_spec = layer.GetPrimAtPath(prim_path) or Sdf.CreatePrimInLayer(layer, prim_path)
    for name, type_name in type_names.items():
        if not layer.GetAttributeAtPath(prim_path.AppendProperty(name)):
            Sdf.AttributeSpec(prim_spec, name, Sdf.ValueTypeNames.Find(str(type_name)))
    return prim_spec


def set_time_samples(layer: Sdf.Layer, attr_path: Sdf.Path, type_name: str, times: np.ndarray, values: np.ndarray,
                     *, clear: bool = True, source=None) -> None:
    """Replace the attribute's time samples, or add to them with clear=False (call inside
    an Sdf.ChangeBlock). With `source` (the input's reader.Track of the attribute), a
    sample equal bit for bit to the input's sample at the same time is written as USD's
    own array of it, read from the input, instead of a new one made from NumPy."""
    if type_name not in _VT_ARRAY:
        raise OutputError(f"{attr_path}: cannot write values of type {type_name}")
    vt_array, dtype, element = _VT_ARRAY[type_name]
    # one conversion of the whole block, then one Vt array per time sample
    block = np.ascontiguousarray(values, dtype=dtype).reshape((len(times), -1) + element)
    stored = stored_arrays(times, block, source, vt_array) if source is not None else {}
    if clear:
        layer.GetAttributeAtPath(attr_path).ClearInfo("timeSamples")  # one call, not one per sample
    set_sample, from_numpy, get = layer.SetTimeSample, vt_array.FromNumpy, stored.get
    for i, (t, v) in enumerate(zip(np.asarray(times).tolist(), block)):
        array = get(i)
        set_sample(attr_path, t, from_numpy(v) if array is None else array)


#: a block of fewer values than this is made from NumPy whole: the search for the input's
#: samples costs about 0.1 ms, what 4,000 quaternions' arrays from NumPy cost
STORED_MIN_VALUES = 16_384


def stored_arrays(times: np.ndarray, block: np.ndarray, source, vt_array) -> dict:
    """{sample index: USD's array of the input's sample} for the samples of `block` (the
    output's values at `times`, in the written dtype) that are the input's sample at the
    same time bit for bit, where `source` (a reader.Track) holds those bits exactly (float32
    and half values; not doubles, which the reader rounds to float32). A Vt array from
    NumPy costs 15-30 ns an element (5-7 us for 200 quaternions); one read from the input
    costs nothing more: a retiming down to 24 or 30 fps copies every sample from a key."""
    samples = source.samples
    if not samples or block.dtype == np.float64 or block.size < STORED_MIN_VALUES:
        return {}
    key_times, times = source.times, np.asarray(times)
    at = np.searchsorted(key_times, times).clip(max=key_times.size - 1)
    hits = np.flatnonzero(key_times[at] == times)
    if not hits.size:
        return {}
    keys = at[hits]
    theirs = _rows(source.values, keys)
    if theirs.dtype != block.dtype:
        theirs = theirs.astype(block.dtype)
    bits = np.dtype(f"u{block.dtype.itemsize}")
    ours = _rows(block, hits)
    same = (ours.view(bits) == theirs.reshape(ours.shape).view(bits)).reshape(hits.size, -1).all(axis=1)
    found = {}
    for i, k in zip(hits[same].tolist(), keys[same].tolist()):
        array = samples[k]
        if array is not None and type(array) is vt_array:
            found[i] = array
    return found


def _rows(array: np.ndarray, index: np.ndarray) -> np.ndarray:
    """array[index], a view (no copy) where the sorted `index` steps evenly, as the samples
    on key times of a resampling at a constant rate do."""
    if index.size > 1:
        step = int(index[1] - index[0])
        if step > 0 and (np.diff(index) == step).all():
            return array[int(index[0]):int(index[-1]) + 1:step]
    return array[index]


def pin_timing(layer: Sdf.Layer, anim_file: AnimationFile, fps: float, last_time: float | None) -> None:
    """framesPerSecond becomes `fps`; timeCodesPerSecond is pinned where it was implied;
    an authored endTimeCode is moved out to `last_time`, the last output sample, where it
    ended before it."""
    # USD falls back to framesPerSecond for an unauthored timeCodesPerSecond: pin it, or
    # every time code would change meaning
    if not layer.HasTimeCodesPerSecond():
        layer.timeCodesPerSecond = float(anim_file.time_codes_per_second)
    layer.framesPerSecond = float(fps)
    if last_time is not None and layer.HasEndTimeCode() and layer.endTimeCode < last_time:
        layer.endTimeCode = float(last_time)


def last_sample_time(results) -> float | None:
    """The latest output sample time over `results` (ResampledAnimation), None if none."""
    ends = [float(r.sample_times[-1]) for r in results if r.sample_times.size and r.tracks]
    return max(ends, default=None)


def stamp_layer(layer: Sdf.Layer, stamp: dict | Callable[[], dict] | None) -> None:
    """Record `stamp` (what made the output: usd_io.stamp; a function that returns it, as
    usd_io.stamp.begin_stamp makes, is called here) in the layer's customLayerData."""
    if callable(stamp):
        stamp = stamp()
    if stamp:
        from .stamp import STAMP_KEY

        data = dict(layer.customLayerData)
        data[STAMP_KEY] = stamp
        layer.customLayerData = data


def drop_shadowed_clips(layer: Sdf.Layer, anim_file: AnimationFile, prim_path: Sdf.Path, written) -> None:
    """Clear the value clips authored on the prim in `layer` where every attribute they
    supply in the input is among `written`: the layer's own samples are stronger than its
    clips, which would only keep pointing at the input's clip layers (a retimed bake of an
    earlier huge output)."""
    spec = layer.GetPrimAtPath(prim_path)
    if spec is None or not (spec.HasInfo("clips") or spec.HasInfo("clipSets")):
        return
    prim = anim_file.stage.GetPrimAtPath(prim_path)
    supplied = {a.GetName() for a in prim.GetAttributes()
                if a.GetResolveInfo().GetSource() == Usd.ResolveInfoSourceValueClips}
    if supplied <= set(written):
        spec.ClearInfo("clips")
        spec.ClearInfo("clipSets")


def edited_root_layer(anim_file: AnimationFile, results: list[ResampledAnimation], fps: float, fmt: str,
                      stamp: dict | Callable[[], dict] | None = None) -> Sdf.Layer:
    """An anonymous copy of the root layer with the resampled time samples in place."""
    layer = copy_root_layer(anim_file, fmt)
    # specs first, then one change block
    for res in results:
        ensure_attribute_specs(layer, res.animation.path, res.animation.type_names(res.tracks))
    with Sdf.ChangeBlock():
        for res in results:
            for name, values in res.tracks.items():
                attr_path = res.animation.path.AppendProperty(name)
                track = res.animation.tracks[name]
                set_time_samples(layer, attr_path, str(track.type_name), res.sample_times, values, source=track)
            if res.tracks:
                drop_shadowed_clips(layer, anim_file, res.animation.path, res.tracks)
        pin_timing(layer, anim_file, fps, last_sample_time(results))
        stamp_layer(layer, stamp)
    return layer


def export_layer(layer: Sdf.Layer, path: Path, fmt: str, dst: Path) -> None:
    """Export `layer` to the temporary `path` in `fmt`; a failure names `dst`, the output."""
    ok = layer.Export(str(path), args={"format": fmt}) if path.suffix == ".usd" else layer.Export(str(path))
    if not ok:
        raise OutputError(f"{dst}: USD could not write the layer; nothing was written, and a previous output there "
                          "is kept")


def _write_usdz(layer: Sdf.Layer, anim_file: AnimationFile, tmp_dir: Path, tmp_out: Path, dst: Path) -> None:
    """A package like the input's: the edited root layer first, then every other file as it was."""
    src = anim_file.path
    writer = Sdf.ZipFileWriter.CreateNew(str(tmp_out))
    if src.suffix.lower() == ".usdz":
        package = Sdf.ZipFile.Open(str(src))
        names = package.GetFileNames()
        root_name = names[0]
        export_layer(layer, tmp_dir / root_name, Path(root_name).suffix.lstrip(".") or "usdc", dst)
        writer.AddFile(str(tmp_dir / root_name), root_name)
        for name in names[1:]:
            dest = tmp_dir / "files" / name
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(bytes(package.GetFile(name)))
            writer.AddFile(str(dest), name)
        writer.Save()
        return
    writer.Discard()
    root = tmp_dir / (src.stem + ".usdc")
    reanchor_asset_paths(layer, src, tmp_dir)
    export_layer(layer, root, "usdc", dst)
    with quiet_stderr():  # USD warns once per missing asset, twice
        _, _, unresolved = UsdUtils.ComputeAllDependencies(str(root))
        missing = sorted({os.path.relpath(p, src.parent.resolve()) if os.path.isabs(p) else p for p in unresolved})
        if missing:
            raise OutputError(
                f"{dst}: a .usdz package must hold every asset the layer uses, and {len(missing)} cannot be found "
                f"from {src}: {', '.join(missing[:8])}{' ...' if len(missing) > 8 else ''}; write a .usda or "
                ".usdc OUTPUT instead (it refers to the assets where they are)")
        if not UsdUtils.CreateNewUsdzPackage(str(root), str(tmp_out)):
            raise OutputError(f"{dst}: USD could not build the package")


def write_text_atomic(path, text: str) -> Path:
    """Write a small text file (a report) atomically, beside itself."""
    from .tempfiles import atomic_file

    with atomic_file(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def output_format(anim_file: AnimationFile, dst: Path) -> str:
    """The layer format to export for `dst`: its extension's, and for .usd (or .usdz's root
    layer) the input's text or crate format."""
    ext = dst.suffix.lower().lstrip(".")
    if ext in ("usda", "usdc"):
        return ext
    return "usda" if anim_file.stage.GetRootLayer().GetFileFormat().formatId == "usda" else "usdc"


@contextlib.contextmanager
def atomic_output(dst: Path):
    """A temporary folder beside `dst` for the write (removed afterwards, whatever happens);
    USD's and the system's write errors become one-line OutputErrors."""
    parent = dst.parent if str(dst.parent) else Path(".")
    try:
        tmp_dir = make_temp_dir(parent)
    except OSError as exc:
        raise write_failure(dst, exc) from None
    try:
        yield tmp_dir
    except (Tf.ErrorException, OSError) as exc:
        raise write_failure(dst, exc) from None
    finally:
        try:
            os.rmdir(tmp_dir)  # empty once the output was renamed out of it: one call
        except OSError:
            shutil.rmtree(tmp_dir, ignore_errors=True)


def write_resampled(anim_file: AnimationFile, results: list[ResampledAnimation], output_path, *, fps: float,
                    stamp: dict | Callable[[], dict] | None = None) -> Path:
    """Write the resampled stage to `output_path` atomically (temporary file, then rename).

    The format follows the extension (.usda, .usdc, .usdz; .usd keeps the input's format).
    `stamp` (usd_io.stamp.make_stamp, or begin_stamp's function) goes into the root layer's customLayerData.
    """
    dst = Path(output_path)
    fmt = output_format(anim_file, dst)
    with atomic_output(dst) as tmp_dir:
        layer = edited_root_layer(anim_file, results, fps, fmt, stamp)
        commit_layer(layer, anim_file, dst, tmp_dir)
    return dst


def commit_layer(layer: Sdf.Layer, anim_file: AnimationFile, dst: Path, tmp_dir: Path) -> None:
    """Export the edited root layer as `dst` (a package like the input's for .usdz, else
    with relative asset paths re-anchored) in `tmp_dir`, then rename it into place."""
    ext = dst.suffix.lower().lstrip(".")
    tmp_out = tmp_dir / ("out." + (ext or "usdc"))
    if ext == "usdz":
        _write_usdz(layer, anim_file, tmp_dir, tmp_out, dst)
    else:
        reanchor_asset_paths(layer, anim_file.path, dst.parent)
        export_layer(layer, tmp_out, output_format(anim_file, dst), dst)
    os.replace(tmp_out, dst)
