"""The write stage for USD outputs (``.usda``, ``.usdc``, ``.usd``, ``.usdz``): a new layer over the input,
which is never rewritten.

The output layer **sublayers the input** (its path relative to the output) and holds only what the bake
adds, as ``over``s at the composed prim paths; with ``usd_flatten`` it is instead the whole composed stage
flattened into one layer; a ``.usdz`` packages the layer, its images and everything it reaches (usd-core's
``UsdUtils.CreateNewUsdzPackage``).  The layer copies the input's stage metadata (upAxis, metersPerUnit,
defaultPrim, time codes) and pins the variant selections the bake was composed with, so it shows what was
baked.  An instanceable prim above a baked mesh is made not instanceable in the layer (each instance has
AO of its own); meshes a PointInstancer expands can't carry per-instance AO in USD: they occlude, and the
report says their AO was not written.

- **Vertex bakes**: ``primvars:ao`` (float), with ``vertex`` interpolation where every point is one vertex
  of the bake, else ``faceVarying``, indexed by corner; ``primvars:displayColor`` multiplied by the AO
  (faceVarying) only with ``usd_display_color``; ``--maps``: ``primvars:bentNormal`` (vector3f, unit, in
  the mesh's own space) and ``primvars:thickness`` (float), interpolated as the AO.
- **Texture bakes**: each AO image (``<stem>_ao[_<material>].png``, or ``.exr``) beside the layer, read by a
  ``UsdUVTexture`` (``aobake_occlusion``, raw colour space) through a ``UsdPrimvarReader_float2``
  (``aobake_st``) of the baked st set, added to each bound material and connected to its
  UsdPreviewSurface's ``inputs:occlusion``.  A generated layout is written as ``primvars:aobake_st``
  (texCoord2f, faceVarying, indexed).  A mesh without a material gets a UsdPreviewSurface of its own,
  bound in the layer.  The bent normal and thickness maps are files beside it, named in the material's
  ``customData`` (``aobake:bentNormal``, ``aobake:thickness``): UsdPreviewSurface has no input for them.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import numpy as np

from aobake.core.errors import OutputError
from aobake.core.settings import BakeSettings
from aobake.io.files import Written, commit_files
from aobake.io.scene import Scene
from aobake.io.usd import UsdMesh
from aobake.output.usd_texture import mesh_parts, texture_files, usd_array

STAGE_METADATA = ("defaultPrim", "upAxis", "metersPerUnit", "kilogramsPerUnit", "startTimeCode", "endTimeCode",
                  "framesPerSecond", "timeCodesPerSecond")


def write_usd_output(scene: Scene, output: Path, settings: BakeSettings, *, ao=None, bent=None, thickness=None,
                     plan=None, images=(), maps=None, distance: float = 1.0) -> Written:
    """Write a vertex bake (``ao`` per scene vertex) or a texture bake (``plan``, ``images``, ``maps``) of a USD
    ``scene`` into ``output``, atomically."""
    from pxr import Sdf, Usd

    source = scene.usd
    if source is None:
        raise OutputError(f"{output}: a USD output is a layer over a USD input's stage; {scene.source.name} is "
                          f"not USD: bake it to a .glb or .gltf")
    output = Path(output)
    suffix = output.suffix.lower()
    changes: list[str] = []
    warnings: list[str] = []
    with tempfile.TemporaryDirectory(prefix="aobake-usd-") as tmp:
        tmp = Path(tmp)
        work = tmp / (output.stem + (".usdc" if suffix == ".usdz" else suffix))
        layer = Sdf.Layer.CreateNew(str(work))
        given = Sdf.Layer.FindOrOpen(str(source.path))
        for key in STAGE_METADATA:
            if given.pseudoRoot.HasInfo(key):
                layer.pseudoRoot.SetInfo(key, given.pseudoRoot.GetInfo(key))
        layer.comment = f"aobake: ambient occlusion baked over {source.path.name} (sublayered, unchanged)"
        layer.subLayerPaths.append(str(source.path.resolve()))
        stage = Usd.Stage.Open(layer, Usd.Stage.LoadAll)
        read = _read_layers(stage, tmp)  # the input's own, as its variants are selected in it
        stage.SetEditTarget(layer)
        _pin_variants(stage, source, changes)
        read += _read_layers(stage, tmp)  # and as the bake selected them (--usd-variant)
        _uninstance(stage, source, changes)
        files: dict[Path, bytes] = {}
        if plan is None:
            _vertex(stage, scene, ao, bent, thickness, settings, changes, warnings)
        else:
            files = texture_files(stage, scene, plan, images, maps or {}, output, tmp, settings, changes, warnings)
        skipped = [m.path for m in source.meshes if m.instancer]
        if skipped:
            warnings.append(f"{len(skipped)} point-instanced mesh instance(s) (e.g. {skipped[0]}) occlude but "
                            f"get no AO in the USD layer: a prototype is shared by its instances "
                            f"(a .glb output carries theirs)")
        if settings.usd_flatten:
            flat = stage.Flatten()
            _relative_assets(flat, tmp, output.parent)
            flat.Export(str(work))
            changes.append(f"the composed stage flattened into {output.name} (--usd-flatten)")
        else:  # the input named relative to the output, in a copy no open stage recomposes
            final = Sdf.Layer.CreateAnonymous(work.suffix)
            final.TransferContent(layer)
            if suffix != ".usdz":
                final.subLayerPaths[0] = os.path.relpath(source.path.resolve(), output.parent.resolve())
            final.Export(str(work))
            changes.append(f"{output.name} sublayers {source.path.name} (unchanged) and adds the AO")
        if suffix == ".usdz":
            files = {output: _package(work)}
            changes.append(f"packaged with its images and every layer it reaches into {output.name}")
        else:
            files[output] = work.read_bytes()
    protected = [scene.source, *read]
    return commit_files(files, tuple(changes), tuple(warnings), protected)


def _read_layers(stage, tmp: Path) -> list[Path]:
    """The layer files ``stage`` reads, but for the output's own (in ``tmp``): inputs, never overwritten."""
    return [Path(used.realPath) for used in stage.GetUsedLayers()
            if used.realPath and Path(used.realPath).parent != tmp]


def _pin_variants(stage, source, changes) -> None:
    """The variant selections the bake saw, authored in the layer."""
    pinned = 0
    for path, name, selection in source.variants:
        prim = stage.GetPrimAtPath(path)
        if prim and selection and not prim.IsInstanceProxy():
            prim.GetVariantSets().GetVariantSet(name).SetVariantSelection(selection)
            pinned += 1
    if pinned:
        changes.append(f"{pinned} variant selection(s) pinned as baked ({', '.join(sorted({f'{n}={s}' for _, n, s in source.variants}))})")


def _uninstance(stage, source, changes) -> None:
    roots = sorted({m.instance_root for m in source.meshes if m.instance_root and not m.instancer})
    for root in roots:
        stage.GetPrimAtPath(root).SetInstanceable(False)
    if roots:
        changes.append(f"{len(roots)} instanceable prim(s) made not instanceable in the layer, so each instance "
                       f"carries its own AO (e.g. {roots[0]})")


def corner_layout(mesh: UsdMesh, parts) -> np.ndarray:
    """(corners,) each corner's row in the concatenation of the mesh's parts' vertices (0 where no triangle
    holds the corner: a hole, a face of fewer than 3 corners)."""
    index = np.zeros(mesh.corners, np.int64)
    offset = 0
    for part in parts:
        record = mesh.primitives[part.primitive]
        index[record.corners] = offset + record.corner_vertex
        offset += part.vertex_count
    return index


def _vertex(stage, scene, ao, bent, thickness, settings, changes, warnings) -> None:
    from pxr import Sdf, UsdGeom, Vt

    source = scene.usd
    counts = {"vertex": 0, "faceVarying": 0}
    for m, parts in mesh_parts(scene).items():
        mesh = source.meshes[m]
        if mesh.instancer:
            continue
        prim = stage.GetPrimAtPath(mesh.path)
        api = UsdGeom.PrimvarsAPI(prim)
        rows = np.concatenate([np.arange(p.vertex_offset, p.vertex_offset + p.vertex_count) for p in parts])
        corner = corner_layout(mesh, parts)
        interpolation = "vertex" if mesh.per_point else "faceVarying"
        counts[interpolation] += 1
        point = np.concatenate([mesh.primitives[p.primitive].vertex_point for p in parts])

        def put(name, kind, values, fill):
            values = np.asarray(values, np.float64)
            primvar = api.CreatePrimvar(name, kind, interpolation)
            if mesh.per_point:  # one value per point: the mean of its vertices (equal, up to rounding)
                width = values.shape[1] if values.ndim == 2 else 1
                flat = values.reshape(len(values), width)
                sums = np.stack([np.bincount(point, flat[:, c], mesh.points) for c in range(width)], axis=1)
                hits = np.bincount(point, minlength=mesh.points)[:, None]
                per = np.where(hits > 0, sums / np.maximum(hits, 1), fill)
                primvar.Set(usd_array(kind, per if values.ndim == 2 else per[:, 0]))
            else:
                primvar.Set(usd_array(kind, values))
                primvar.SetIndices(Vt.IntArray.FromNumpy(corner.astype(np.int32)))
            primvar.GetAttr().SetCustomDataByKey("aobake", "baked by aobake")
            return primvar

        put("ao", Sdf.ValueTypeNames.FloatArray, np.clip(ao[rows], 0, 1), 1.0)
        if thickness is not None:
            put("thickness", Sdf.ValueTypeNames.FloatArray, np.clip(thickness[rows], 0, 1), 0.0)
        if bent is not None:
            local = bent[rows] @ mesh.world[:3, :3]  # a direction: n_local = M^T n_world, then unit
            with np.errstate(invalid="ignore", divide="ignore"):
                local /= np.linalg.norm(local, axis=1, keepdims=True)
            put("bentNormal", Sdf.ValueTypeNames.Vector3fArray, np.nan_to_num(local), 0.0)
        if settings.usd_display_color:
            _display_color(prim, mesh, np.clip(ao[rows], 0, 1)[corner], settings)
    changes.append(f"vertex AO written as primvars:ao on {sum(counts.values())} mesh(es) "
                   f"({counts['vertex']} vertex, {counts['faceVarying']} faceVarying)")
    if settings.usd_display_color:
        changes.append("primvars:displayColor multiplied by the AO (faceVarying) (--usd-display-color)")
    changes += [f"vertex {what} written as primvars:{name}" for what, name, v in
                (("bent normals", "bentNormal", bent), ("thickness", "thickness", thickness)) if v is not None]


def _display_color(prim, mesh: UsdMesh, corner_ao: np.ndarray, settings) -> None:
    """displayColor = the mesh's own (per corner) times AO, or AO alone with ``existing_color`` "replace"."""
    from pxr import Sdf, Usd, UsdGeom

    api = UsdGeom.PrimvarsAPI(prim)
    colour = np.ones((mesh.corners, 3))
    old = api.GetPrimvar("displayColor")
    if old and old.HasValue() and settings.existing_color == "multiply":
        values = np.asarray(old.ComputeFlattened(Usd.TimeCode.Default()), np.float64).reshape(-1, 3)
        counts = np.asarray(UsdGeom.Mesh(prim).GetFaceVertexCountsAttr().Get(), np.int64)
        indices = np.asarray(UsdGeom.Mesh(prim).GetFaceVertexIndicesAttr().Get(), np.int64)
        interp = old.GetInterpolation()
        if interp == "constant" and len(values):
            colour[:] = values[0]
        elif interp == "uniform" and len(values) >= len(counts):
            colour = values[np.repeat(np.arange(len(counts)), counts)]
        elif interp in ("vertex", "varying") and len(values) > indices.max():
            colour = values[indices]
        elif interp == "faceVarying" and len(values) >= mesh.corners:
            colour = values[: mesh.corners]
    shown = api.CreatePrimvar("displayColor", Sdf.ValueTypeNames.Color3fArray, "faceVarying")
    shown.BlockIndices()
    shown.Set(usd_array(Sdf.ValueTypeNames.Color3fArray, colour * corner_ao[:, None]))


# -- flattening and packaging ------------------------------------------------------

def _relative_assets(layer, tmp: Path, folder: Path) -> None:
    """A flattened layer's asset paths (anchored by Flatten) relative to the output's folder again: the
    bake's own images by name, the input's textures relative to where they lie."""
    from pxr import UsdUtils

    tmp, folder = tmp.resolve(), folder.resolve()

    def relative(asset: str) -> str:
        if not asset or not os.path.isabs(asset):
            return asset
        if Path(asset).parent == tmp:
            return "./" + Path(asset).name
        return os.path.relpath(asset, folder)

    UsdUtils.ModifyAssetPaths(layer, relative)


def _package(work: Path) -> bytes:
    """The .usdz of the layer ``work`` and everything it reaches (usd-core's packaging)."""
    from pxr import Sdf, UsdUtils

    target = work.with_suffix(".usdz")
    with quiet_stderr():
        ok = UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(work)), str(target))
    if not ok or not target.exists():
        raise OutputError(f"{target.name}: usd-core could not package the layer and its dependencies")
    return target.read_bytes()


@contextlib.contextmanager
def quiet_stderr():
    """usd-core's C++ warnings (printed to the process's stderr) held back while it packages: the packager
    warns about every dependency path it remaps."""
    fd = os.dup(2)
    try:
        with open(os.devnull, "w") as sink:
            os.dup2(sink.fileno(), 2)
            yield
    finally:
        os.dup2(fd, 2)
        os.close(fd)
