"""A re-bake of aobake's own output is a fixed point: the same layout decisions, and the same bytes.

The marks (``io.marks``) say what aobake wrote: the occlusion maps it wired, the vertex colours, and now
which maps lie on a layout it generated.  Baking the output again with the same settings finds a generated
atlas again (one image for the materials that shared it, on the sets that hold it) and writes over what it
wrote before, so the file comes back byte for byte.  (Before: the truck's atlas came back as four images,
one per material, and every re-bake added its AO beside the last.)
"""

from __future__ import annotations

import io

import numpy as np
import pygltflib
import pytest

import aobake

from conftest import asset, errors_of, validate

KINDS = {  # every output kind the marks cover: occlusion maps (an atlas, own UVs; glb, gltf) and vertex AO
    "atlas glb": (".glb", {"texture": 128}),
    "atlas gltf": (".gltf", {"texture": 128}),
    "atlas --uv generate": (".glb", {"texture": 128, "uv": "generate"}),
    "colour": (".glb", {}),
    "uv ramp": (".glb", {"encoding": "uv"}),
    "attribute": (".glb", {"encoding": "attribute"}),
}


def baked_twice(tmp_path, source, suffix, settings):
    """The files of a bake of ``source`` and of a bake of that output, with the same settings."""
    first, second = tmp_path / "first", tmp_path / "second"
    first.mkdir()
    second.mkdir()
    aobake.bake(source, first / f"o{suffix}", **settings)
    aobake.bake(first / f"o{suffix}", second / f"o{suffix}", **settings)
    return ({p.name: p.read_bytes() for p in first.iterdir()}, {p.name: p.read_bytes() for p in second.iterdir()})


@pytest.mark.parametrize("kind", KINDS)
def test_a_rebake_with_the_same_settings_writes_the_same_bytes(tmp_path, kind):
    """The truck: four materials, one generated atlas shared by all (its own UVs overlap), an instanced
    mesh (copied for vertex AO), node transforms."""
    suffix, settings = KINDS[kind]
    first, second = baked_twice(tmp_path, asset("CesiumMilkTruck.glb"), suffix, settings)
    assert first.keys() == second.keys()
    for name in first:
        assert first[name] == second[name], name
    report, = validate(tmp_path / "second" / f"o{suffix}")
    assert not errors_of(report)


def occlusion_images(path) -> dict[int, np.ndarray]:
    """{texture: 8-bit pixels} of the occlusion maps a .glb's materials name."""
    from PIL import Image

    gltf = pygltflib.GLTF2().load(str(path))
    blob = gltf.binary_blob()
    out = {}
    for material in gltf.materials:
        info = material.occlusionTexture
        if info is not None and info.index not in out:
            view = gltf.bufferViews[gltf.images[gltf.textures[info.index].source].bufferView]
            start = view.byteOffset or 0
            out[info.index] = np.asarray(Image.open(io.BytesIO(blob[start:start + view.byteLength])))
    return out


def test_an_atlas_marked_before_layouts_were_is_found_again(tmp_path):
    """A file baked before the marks named generated layouts: one AO texture wired into several materials
    is an atlas all the same, and comes back as one image, texel for texel."""
    first = tmp_path / "first.glb"
    aobake.bake(asset("CesiumMilkTruck.glb"), first, texture=128)
    gltf = pygltflib.GLTF2().load(str(first))
    marks = [m.occlusionTexture.extras["aobake"] for m in gltf.materials]
    assert all(mark == {"occlusion": "baked", "layout": "generated"} for mark in marks)
    for mark in marks:
        del mark["layout"]
    old = tmp_path / "old.glb"
    gltf.save(str(old))
    again = tmp_path / "again.glb"
    aobake.bake(old, again, texture=128)
    before, after = occlusion_images(first), occlusion_images(again)
    assert len(before) == len(after) == 1
    assert np.array_equal(next(iter(before.values())), next(iter(after.values())))


def test_a_converted_mesh_rebakes_to_the_same_map(tmp_path):
    """An OBJ baked into a .glb (a generated atlas for its one part): the .glb holds float32 positions, the
    OBJ float64, and the map's 8-bit texels are the same."""
    first, second = baked_twice(tmp_path, asset("teapot.obj"), ".glb", {"texture": 64})
    assert first == second


def test_a_gltf_baked_again_keeps_every_buffer(tmp_path):
    """A vertex bake of a texture-baked .gltf adds a buffer; it was written as o.aobake.bin, over the
    first bake's buffer of that name, which the file still names (its geometry): the validator found the
    buffer's length wrong.  Each buffer gets a file of its own."""
    first, second = tmp_path / "first", tmp_path / "second"
    first.mkdir()
    second.mkdir()
    aobake.bake(asset("CesiumMilkTruck.glb"), first / "o.gltf", texture=128)
    aobake.bake(first / "o.gltf", second / "o.gltf")
    import json

    uris = [b["uri"] for b in json.loads((second / "o.gltf").read_text())["buffers"]]
    assert len(set(uris)) == len(uris) == 3
    report, = validate(second / "o.gltf")
    assert not errors_of(report)
