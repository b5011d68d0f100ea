"""Writing resampled animations: the input stage's root layer, with only the resampled
attributes' time samples replaced and framesPerSecond updated; atomic, never in place
unless asked."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
from pxr import Sdf, Tf, UsdUtils, Vt

from .errors import OutputError
from .reader import USD_EXTENSIONS, AnimationFile
from .resample import ResampledAnimation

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
        raise OutputError(f"{dst}: OUTPUT is the INPUT; pass --in-place to overwrite it")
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


def _reanchor_asset_paths(layer: Sdf.Layer, source: Path, dst_dir: Path) -> None:
    """Relative asset paths (sublayers, references, textures) keep pointing at the same files
    from the output's directory; files inside a .usdz source become package paths into it."""
    src_dir = source.parent
    in_package = source.suffix.lower() == ".usdz"
    if src_dir.resolve() == dst_dir.resolve() and not in_package:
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


def ensure_attribute_specs(layer: Sdf.Layer, prim_path: Sdf.Path, tracks: dict) -> Sdf.PrimSpec:
    """The prim's spec (an over where the animation is authored in another layer) and a
    spec for each of `tracks` (name -> reader Track); returns the prim spec."""
    prim_spec = layer.GetPrimAtPath(prim_path) or Sdf.CreatePrimInLayer(layer, prim_path)
    for name, track in tracks.items():
        if not layer.GetAttributeAtPath(prim_path.AppendProperty(name)):
            Sdf.AttributeSpec(prim_spec, name, track.type_name)
    return prim_spec


def set_time_samples(layer: Sdf.Layer, attr_path: Sdf.Path, type_name: str, times: np.ndarray, values: np.ndarray,
                     *, clear: bool = True) -> None:
    """Replace the attribute's time samples, or add to them with clear=False (call inside
    an Sdf.ChangeBlock)."""
    if type_name not in _VT_ARRAY:
        raise OutputError(f"{attr_path}: cannot write values of type {type_name}")
    vt_array, dtype, element = _VT_ARRAY[type_name]
    # one conversion of the whole block, then one Vt array per time sample
    block = np.ascontiguousarray(values, dtype=dtype).reshape((len(times), -1) + element)
    if clear:
        layer.GetAttributeAtPath(attr_path).ClearInfo("timeSamples")  # one call, not one per sample
    set_sample, from_numpy = layer.SetTimeSample, vt_array.FromNumpy
    for t, v in zip(np.asarray(times).tolist(), block):
        set_sample(attr_path, t, from_numpy(v))


def pin_frame_rate(layer: Sdf.Layer, anim_file: AnimationFile, fps: float) -> None:
    # USD falls back to framesPerSecond for an unauthored timeCodesPerSecond: pin it, or
    # every time code would change meaning
    if not layer.HasTimeCodesPerSecond():
        layer.timeCodesPerSecond = float(anim_file.time_codes_per_second)
    layer.framesPerSecond = float(fps)


def edited_root_layer(anim_file: AnimationFile, results: list[ResampledAnimation], fps: float, fmt: str) -> Sdf.Layer:
    """An anonymous copy of the root layer with the resampled time samples in place."""
    layer = copy_root_layer(anim_file, fmt)
    # specs first, then one change block
    for res in results:
        ensure_attribute_specs(layer, res.animation.path, {n: res.animation.tracks[n] for n in res.tracks})
    with Sdf.ChangeBlock():
        for res in results:
            for name, values in res.tracks.items():
                attr_path = res.animation.path.AppendProperty(name)
                set_time_samples(layer, attr_path, str(res.animation.tracks[name].type_name), res.sample_times, values)
        pin_frame_rate(layer, anim_file, fps)
    return layer


def _export(layer: Sdf.Layer, path: Path, fmt: str) -> None:
    ok = layer.Export(str(path), args={"format": fmt}) if path.suffix == ".usd" else layer.Export(str(path))
    if not ok:
        raise OutputError(f"{path}: USD could not write the layer")


def _write_usdz(layer: Sdf.Layer, anim_file: AnimationFile, tmp_dir: Path, tmp_out: Path) -> None:
    """A package like the input's: the edited root layer first, then every other file as it was."""
    src = anim_file.path
    writer = Sdf.ZipFileWriter.CreateNew(str(tmp_out))
    if src.suffix.lower() == ".usdz":
        package = Sdf.ZipFile.Open(str(src))
        names = package.GetFileNames()
        root_name = names[0]
        _export(layer, tmp_dir / root_name, Path(root_name).suffix.lstrip(".") or "usdc")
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
    _reanchor_asset_paths(layer, src, tmp_dir)
    _export(layer, root, "usdc")
    if not UsdUtils.CreateNewUsdzPackage(str(root), str(tmp_out)):
        raise OutputError(f"{tmp_out}: USD could not build the package")


def write_resampled(anim_file: AnimationFile, results: list[ResampledAnimation], output_path, *, fps: float) -> Path:
    """Write the resampled stage to `output_path` atomically (temporary file, then rename).

    The format follows the extension (.usda, .usdc, .usdz; .usd keeps the input's format).
    """
    dst = Path(output_path)
    ext = dst.suffix.lower().lstrip(".")
    source_fmt = anim_file.stage.GetRootLayer().GetFileFormat().formatId
    fmt = ext if ext in ("usda", "usdc") else ("usda" if source_fmt == "usda" else "usdc")
    tmp_dir = Path(tempfile.mkdtemp(prefix=".warpquat-", dir=dst.parent if str(dst.parent) else "."))
    try:
        layer = edited_root_layer(anim_file, results, fps, fmt)
        tmp_out = tmp_dir / ("out." + (ext or "usdc"))
        try:
            if ext == "usdz":
                _write_usdz(layer, anim_file, tmp_dir, tmp_out)
            else:
                _reanchor_asset_paths(layer, anim_file.path, dst.parent)
                _export(layer, tmp_out, fmt)
        except Tf.ErrorException as exc:
            raise OutputError(f"{dst}: USD could not write: {' '.join(str(exc).split())}") from None
        os.replace(tmp_out, dst)
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)
    return dst
