"""``aobake view``: the views as arrays (aobake/tools/view/surfaces.py) against the bake's own values, the
command's refusals, and the viewer itself in a real headless Chromium (tools/viewer/view_check.mjs), driven
through its own controls, for every output kind: AO on and off differ where the AO is dark, a bake compared
with itself is black in the heat map, the console has no error, nothing is fetched off the machine, and
Ctrl-C stops the command at once, without a traceback."""

from __future__ import annotations

import base64
import importlib
import io
import json
import os
import select
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from click.testing import CliRunner

from aobake import compute_ao
from aobake.core.errors import LoadError, SettingsError
from aobake.core.settings import DEFAULTS
from aobake.pipeline import bake
from aobake.tools.cli import main
from aobake.tools.preview import heat, linear_to_srgb, read_look, srgb_to_linear
from aobake.tools.view.glb import WHITE, as_shown, encode, tone, untone
from aobake.tools.view.surfaces import (Surface, check_same_model, clip, difference, domains, heat_surfaces,
                                        legend, surfaces)

from conftest import IN_CI, ROOT, VIEWER, ensure_viewer, node_for

SAMPLE = ROOT / "samples" / "blocks.glb"
MAPS = ("ao", "bent-normal", "thickness")


@pytest.fixture(scope="module")
def bakes(tmp_path_factory):
    """The sample baked as each kind of output (small and fast): per vertex (COLOR_0, with the maps'
    attributes), in the other two vertex encodings, as a 64^2 map in a .glb, and as a .gltf with the maps."""
    folder = tmp_path_factory.mktemp("view")
    kinds = {"vertex": DEFAULTS.replace(maps=MAPS), "attribute": DEFAULTS.replace(encoding="attribute"),
             "uv": DEFAULTS.replace(encoding="uv"), "texture": DEFAULTS.replace(texture=64),
             "maps": DEFAULTS.replace(texture=64, maps=MAPS)}
    out = {}
    for kind, settings in kinds.items():
        out[kind] = folder / (f"{kind}.gltf" if kind == "maps" else f"{kind}.glb")
        bake(SAMPLE, out[kind], settings)
    # a map alone, on the atlas the texture bake wrote, and its report (what --report writes)
    out["alone"] = folder / "alone.json"
    out["alone"].write_text(json.dumps(bake(out["texture"], folder / "alone.png", texture=64).to_dict()))
    return out


def needs(module: str, extra: str):
    """``module`` of an extra the test extra has: skips where it is missing, fails in CI."""
    try:
        return importlib.import_module(module)
    except ImportError:
        if IN_CI:
            pytest.fail(f'{module} is not installed in CI (pip install -e ".[test]" installs it)')
        pytest.skip(f'{module} not installed (pip install -e ".[{extra}]")')


# -- the views as arrays ------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind, tolerance", [("vertex", 1e-6), ("attribute", 1e-6), ("uv", 1.0 / 255),
                                             ("draco", 1e-6), ("meshopt", 1e-6)])
def test_ao_alone_is_the_baked_vertex_ao(bakes, kind, tolerance, tmp_path):
    """Each vertex's colour shows its AO as the bake computed it: float COLOR_0 and ``_OCCLUSION`` to float32
    rounding, the ``uv`` encoding's 256-texel ramp to one 8-bit step (its texel values); a Draco or meshopt
    output (decoded on reading) as its plain twin."""
    expected = compute_ao(SAMPLE).vertex_ao
    if kind in ("draco", "meshopt"):
        needs({"draco": "DracoPy", "meshopt": "meshopt"}[kind], "compressed")
        bakes = {kind: tmp_path / f"{kind}.glb"}
        bake(SAMPLE, bakes[kind], DEFAULTS.replace(compress=kind))
    shown = surfaces(read_look(bakes[kind]), "AO alone")
    assert all(s.texture is None and not s.lit for s in shown)
    colours = np.concatenate([s.colors for s in shown])
    np.testing.assert_allclose(linear_to_srgb(colours), np.repeat(expected[:, None], 3, axis=1), atol=tolerance)


def test_ao_alone_is_the_baked_map(bakes):
    """A texture bake: one surface a map (the parts of an atlas drawn as one mesh), its texture the AO map,
    texel for texel where a triangle covers the texel (the baked values to the written map's 8-bit
    rounding); lit, it is the base colour times that AO."""
    look = read_look(bakes["texture"])
    maps = [image.values for image in compute_ao(SAMPLE, texture=64).images]
    found = domains(look)
    alone, lit, bare = surfaces(look, "AO alone"), surfaces(look, "lit", True), surfaces(look, "lit", False)
    assert len(found) == len(maps) == 1 and found[0].parts == tuple(range(len(look.scene.parts)))
    assert len(alone[0].positions) == len(look.scene.vertices)
    shown, covered = alone[0].texture, found[0].covered.reshape(64, 64)
    assert shown.shape == (64, 64, 3) and not alone[0].lit and lit[0].lit and covered.mean() > 0.3
    written = look.parts[0].ao_texture.pixels[..., 0]
    np.testing.assert_allclose(shown[..., 0][covered], written[covered], atol=1e-9)
    assert np.abs(shown[..., 0][covered] - maps[0][covered]).max() <= 0.5 / 255 + 1e-6  # 8-bit PNG
    on, off = lit[0].texture[covered], bare[0].texture[covered]
    np.testing.assert_allclose(on, linear_to_srgb(srgb_to_linear(off) * written[covered][:, None]), atol=1e-6)


@pytest.mark.parametrize("name", ["CesiumMilkTruck.glb", "WaterBottle/PF_WaterBottle_MR.gltf"])
def test_ao_alone_on_real_assets_is_the_written_map(name, tmp_path):
    """Real assets: the truck (four materials, a generated atlas, an instanced wheel, parts that had no UVs)
    and the water bottle (its own ORM, the bake multiplied into R): AO alone shows each map's written R, texel
    for texel wherever a triangle covers the texel, on every surface."""
    from conftest import asset

    out = tmp_path / "baked.gltf"
    bake(asset(name), out, DEFAULTS.replace(texture=128))
    look = read_look(out)
    found, alone = domains(look), surfaces(look, "AO alone")
    maps = [d for d in found if d.shape is not None]
    assert maps and len(found) == len(alone)
    for domain, surface in zip(found, alone):
        if domain.shape is None:
            continue
        written = look.parts[domain.parts[0]].ao_texture.pixels[..., 0]
        covered = domain.covered.reshape(written.shape)
        assert covered.mean() > 0.1
        np.testing.assert_allclose(surface.texture[..., 0][covered], written[covered], atol=1e-9)


def test_a_map_alone_is_viewed_through_its_report(bakes, tmp_path):
    """``aobake bake model.glb ao.png --report r.json``, then ``aobake view r.json``: the map on the model's
    UVs (here, the atlas an earlier bake wrote) shows as the same bake wired into a glTF does, texel for
    texel; a report naming no map alone is refused."""
    from aobake.tools.view.report import read_report

    report = tmp_path / "alone.json"
    run = CliRunner().invoke(main, ["bake", str(bakes["texture"]), str(tmp_path / "alone.png"), "--texture", "64",
                                    "--report", str(report), "-q"])  # the command's own report
    assert run.exit_code == 0, run.output
    look = read_report(report)
    assert look.sources() == ["occlusionTexture"]
    mine, wired = surfaces(look, "AO alone"), surfaces(read_look(bakes["texture"]), "AO alone")
    assert len(mine) == len(wired) == 1
    np.testing.assert_array_equal(mine[0].texture, wired[0].texture)
    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps({**json.loads(report.read_text()), "uv": []}))
    with pytest.raises(LoadError, match="broken.json: reports 1 map"):
        read_report(broken)


def test_maps_show_as_stored(bakes):
    """Bent normals and thickness, per vertex (attributes) and per texel (files beside the .gltf): in
    [0, 1], the bent normal a tangent-space map's blue (texels) or a unit vector's 0.5 + 0.5 v (vertices)."""
    for kind in ("vertex", "maps"):
        look = read_look(bakes[kind])
        bent, thick = surfaces(look, "bent normal"), surfaces(look, "thickness")
        for b, t in zip(bent, thick):
            values = b.texture if b.texture is not None else linear_to_srgb(b.colors)
            assert 0 <= values.min() and values.max() <= 1
            if kind == "vertex":  # 0.5 + 0.5 v of unit v
                np.testing.assert_allclose(np.linalg.norm(2 * values - 1, axis=1), 1, atol=1e-5)
            else:
                assert values[..., 2].mean() > values[..., 0].mean()
            grey = t.texture if t.texture is not None else linear_to_srgb(t.colors)
            assert np.ptp(grey) > 0.05 and np.allclose(grey[..., 0], grey[..., 2])
    with pytest.raises(SettingsError, match="no thickness map"):
        surfaces(read_look(bakes["texture"]), "thickness")


def test_a_bake_compared_with_itself_differs_nowhere(bakes):
    for kind in ("vertex", "texture"):
        found = difference(read_look(bakes[kind]), read_look(bakes[kind]))
        assert found.mean == found.max == 0 and all(not v.any() for v in found.values)
        shown = heat_surfaces(found)
        assert all((s.colors if s.colors is not None else s.texture).max() == 0 for s in shown)  # black


def test_the_difference_of_two_bakes_is_their_ao_apart(bakes, tmp_path):
    """Two vertex bakes: |dAO| per vertex is the two computations' difference; a vertex bake against a texture
    bake is read at the map's texels, and differs (within what separates them) but not everywhere."""
    cones = tmp_path / "cones.glb"
    bake(SAMPLE, cones, DEFAULTS.replace(method="cones"))
    found = difference(read_look(bakes["vertex"]), read_look(cones))
    expected = np.abs(compute_ao(SAMPLE).vertex_ao - compute_ao(SAMPLE, method="cones").vertex_ao)
    np.testing.assert_allclose(np.concatenate(found.values), expected, atol=1e-6)
    assert found.max == pytest.approx(expected.max(), abs=1e-6) and found.mean > 0
    mixed = difference(read_look(bakes["vertex"]), read_look(bakes["texture"]))
    assert all(d.shape == (64, 64) for d in mixed.domains)  # the texture's texels
    assert 0 < mixed.mean < 0.1 and mixed.max > mixed.p99 > 0


def test_the_heat_maps_scale():
    """Black at 0, red at a third of the scale, yellow at two thirds, white from the scale up; the legend runs
    from black to white."""
    np.testing.assert_allclose(heat(np.array([0.0, 0.1, 0.2, 0.3, 0.9]), 0.3),
                               [[0, 0, 0], [1, 0, 0], [1, 1, 0], [1, 1, 1], [1, 1, 1]], atol=1e-12)
    bar = legend(0.5, width=64)
    assert bar.shape == (20, 64, 3) and bar[:, 0].max() == 0 and bar[:, -1].min() == 1
    assert np.all(np.diff(bar[0].sum(axis=1)) >= 0)


def test_a_different_model_is_refused(bakes, tmp_path):
    other = tmp_path / "crate.glb"
    bake(ROOT / "samples" / "crate_low.glb", other, DEFAULTS)
    with pytest.raises(SettingsError, match="crate.glb is not a bake of the model in"):
        check_same_model(read_look(bakes["vertex"]), read_look(other))


def test_the_split_cuts_triangles_along_the_plane():
    """A unit square cut at x = 0.3: the two sides' areas are 0.3 and 0.7, and every new vertex's colour
    (here: its own x) and UV are interpolated along the cut edge."""
    square = Surface(np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]), np.full((4, 3), np.nan),
                     np.array([[0, 1, 2], [0, 2, 3]]), colors=np.array([[0.0] * 3, [1.0] * 3, [1.0] * 3, [0.0] * 3]),
                     uv=np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]]))

    def area(s):
        p = s.positions[s.faces]
        return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()

    left, right = clip(square, 0, 0.3, True), clip(square, 0, 0.3, False)
    assert area(left) == pytest.approx(0.3) and area(right) == pytest.approx(0.7)
    for side in (left, right):
        used = np.unique(side.faces)
        np.testing.assert_allclose(side.colors[used, 0], side.positions[used, 0], atol=1e-12)
        np.testing.assert_allclose(side.uv[used], side.positions[used, :2], atol=1e-12)
    assert left.positions[np.unique(left.faces), 0].max() == pytest.approx(0.3)


def test_untone_inverts_the_viewers_tone_map():
    """three.js's ACES Filmic curve after ``untone`` gives back the value meant: greys to rounding, black
    exactly; the heat map's colours as the legend shows them, which still run from black to white and get
    brighter with the difference."""
    grey = np.repeat(np.linspace(0, WHITE, 50)[:, None], 3, axis=1)
    np.testing.assert_allclose(tone(untone(grey)), grey, atol=1e-9)
    assert tone(untone(np.zeros(3))).max() == pytest.approx(0, abs=1e-6)
    bar = as_shown(legend(0.25, width=64))[0]
    assert bar[0].max() < 1e-6 and bar[-1].min() > 0.99
    assert np.all(np.diff(bar @ [0.2126, 0.7152, 0.0722]) > 0)  # (luminance)
    assert bar[21, 0] > 0.9 and bar[21, 1:].max() < 0.15  # a third of the scale: still red


def test_the_viewers_glb_holds_every_part(bakes):
    import pygltflib

    look = read_look(bakes["maps"])
    for show in ("lit", "AO alone", "thickness"):
        gltf = pygltflib.GLTF2.load_from_bytes(encode(surfaces(look, show)))
        assert len(gltf.meshes) == len(gltf.images) == 1  # one atlas: one mesh, one image
        assert gltf.accessors[gltf.meshes[0].primitives[0].attributes.POSITION].count == len(look.scene.vertices)
        assert (show != "lit") == bool(gltf.materials[0].extensions.get("KHR_materials_unlit") is not None)


# -- the command's refusals -----------------------------------------------------------------------------------

@pytest.fixture
def no_server(monkeypatch):
    """viser's server, replaced by one that fails the test if it is ever started."""
    monkeypatch.setattr(needs("viser", "view"), "ViserServer", lambda *a, **k: pytest.fail("a server was started"))


def test_bad_input_is_refused_before_anything_is_served(tmp_path, no_server):
    junk = tmp_path / "junk.glb"
    junk.write_bytes(b"not a glb at all")
    obj = tmp_path / "model.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    notes = tmp_path / "notes.json"
    notes.write_text("{}")
    cases = [(tmp_path / "missing.glb", "missing.glb: no such file"), (obj, "model.obj: aobake view shows glTF"),
             (junk, "junk.glb"), (SAMPLE, "blocks.glb: no AO in it"),
             (notes, "notes.json: not the report of an aobake bake")]
    for path, message in cases:
        run = CliRunner().invoke(main, ["view", str(path), "--no-browser"])
        assert run.exit_code == 3, (path, run.output)
        assert message in run.output


def test_a_compare_of_another_model_is_refused(bakes, tmp_path, no_server):
    other = tmp_path / "crate.glb"
    bake(ROOT / "samples" / "crate_low.glb", other, DEFAULTS)
    run = CliRunner().invoke(main, ["view", str(bakes["vertex"]), "--compare", str(other), "--no-browser"])
    assert run.exit_code == 2 and "is not a bake of the model in" in run.output
    run = CliRunner().invoke(main, ["view", str(bakes["vertex"]), "--compare", str(tmp_path / "nope.glb")])
    assert run.exit_code == 3 and "nope.glb: no such file" in run.output


def test_without_viser_the_command_says_how_to_install_it(bakes, monkeypatch):
    monkeypatch.setitem(sys.modules, "viser", None)  # import viser: ImportError
    run = CliRunner().invoke(main, ["view", str(bakes["vertex"]), "--no-browser"])
    assert run.exit_code == 2 and 'pip install "aobake[view]"' in run.output


# -- the viewer in a real browser -------------------------------------------------------------------------------

def start(path, *args):
    """``aobake view PATH ARGS --no-browser --port 0`` in a subprocess, and the URL it prints."""
    process = subprocess.Popen([sys.executable, str(ROOT / "cli.py"), "view", str(path), *map(str, args),
                                "--no-browser", "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    deadline, line = time.monotonic() + 120, ""
    while time.monotonic() < deadline and "http://" not in line:
        ready, _, _ = select.select([process.stdout], [], [], 1.0)
        if ready:
            line = process.stdout.readline()
        if process.poll() is not None:
            pytest.fail(f"aobake view exited {process.returncode}: {process.stderr.read()[-2000:]}")
    assert "http://" in line, "aobake view printed no URL"
    return process, line.split("http://", 1)[1].split()[0]


def stop(process) -> tuple[int, str, float]:
    """Ctrl-C (SIGINT) to the command: its exit code, stderr and how long it took to stop."""
    started = time.monotonic()
    process.send_signal(signal.SIGINT)
    try:
        _, err = process.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        pytest.fail("aobake view did not stop within 20 s of Ctrl-C")
    return process.returncode, err, time.monotonic() - started


def pixels(data_url: str) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(base64.b64decode(data_url.split(",", 1)[1]))).convert("RGBA"), int)


def assert_ao_shows_where_it_is(grabs) -> None:
    """AO on and off differ where AO alone is dark, and barely where it is white; the model covers the same
    pixels in all three (the background is transparent)."""
    on, off, ao = (pixels(grabs[k]) for k in ("on", "off", "ao"))
    model = ao[..., 3] > 0
    assert model.sum() > 2000 and np.array_equal(model, on[..., 3] > 0) and np.array_equal(model, off[..., 3] > 0)
    dark, clear = model & (ao[..., 0] < 180), model & (ao[..., 0] >= 254)
    change = np.abs(on[..., :3] - off[..., :3]).sum(axis=2)
    assert dark.sum() > 100 and clear.sum() > 100, "no occluded or no open pixel in view"
    assert (change[dark] > 6).mean() > 0.95  # occluded: the AO toggle changes what is seen
    assert (change[clear] <= 6).mean() > 0.95  # open (AO at least 254/255): next to nothing changes
    assert ao[model][:, 0].max() >= 254  # AO 1 shows white: the tone map undone


def test_every_output_kind_in_the_viewer(bakes):
    """One headless Chromium visits a viewer per output kind (vertex AO with its maps, a texture .glb, a .gltf
    with its maps, a map alone through its report), clicking through its controls."""
    node = node_for(ensure_viewer(), "the aobake view check")
    needs("viser", "view")
    toggles = [{"grab": "on"}, {"set": ["AO", False]}, {"grab": "off"}, {"set": ["show", "AO alone"]}, {"grab": "ao"}]
    maps = [{"set": ["show", "bent normal"]}, {"grab": "bent"}, {"set": ["show", "thickness"]}, {"grab": "thickness"}]
    heat_map = [{"set": ["compare", "|difference|"]}, {"grab": "heat"}]
    lights = [{"set": ["show", "lit"]}, {"set": ["sky light", False]}, {"grab": "back off"},
              {"set": ["AO", True]}, {"grab": "back on"}]  # the back light alone, AO off and on
    pages = [(bakes["vertex"], ["--compare", bakes["vertex"]], toggles + maps + heat_map),  # itself: black
             (bakes["texture"], ["--compare", bakes["vertex"]], toggles + heat_map),  # another bake: not black
             (bakes["maps"], [], toggles + maps + [{"set": ["wireframe", True]}, {"grab": "wire"}]),
             (bakes["alone"], [], toggles + lights)]  # a map alone, through its report
    servers = [start(path, *args) for path, args, _ in pages]
    try:
        plan = bakes["vertex"].parent / "pages.json"
        plan.write_text(json.dumps([{"url": f"http://{url}", "steps": steps}
                                    for (_, url), (_, _, steps) in zip(servers, pages)]))
        out = plan.with_name("found.json")
        run = subprocess.run([node, str(VIEWER / "view_check.mjs"), str(plan), str(out)], capture_output=True,
                             text=True, timeout=600)
        assert run.returncode == 0 and out.is_file(), run.stdout[-2000:] + run.stderr[-2000:]
        found = json.loads(out.read_text())
        print("view_check seconds:", [page["seconds"] for page in found])
    finally:
        stopped = [stop(process) for process, _ in servers]
    for (path, _, _), page in zip(pages, found):
        assert page["errors"] == [] and page["offline"] == [], (path.name, page["errors"], page["offline"])
        assert_ao_shows_where_it_is(page["grabs"])
    for page in (found[0], found[2]):  # the maps: a bent normal's colours, thickness's grey, unlike AO alone
        ao, bent, thick = (pixels(page["grabs"][k]) for k in ("ao", "bent", "thickness"))
        model = ao[..., 3] > 0
        assert np.ptp(bent[model][:, :3], axis=1).mean() > 20
        if page is found[2]:  # a tangent-space map: the flat normal's blue
            assert bent[model][:, 2].mean() > bent[model][:, 0].mean() + 20
        assert np.abs(thick[model][:, 0] - thick[model][:, 2]).max() <= 2
        assert np.abs(thick[model][:, 0] - ao[model][:, 0]).mean() > 10
    thick, wire = (pixels(found[2]["grabs"][k]) for k in ("thickness", "wire"))  # the edges over the view
    model = thick[..., 3] > 0
    assert (np.abs(wire - thick)[..., :3].sum(axis=2)[model] > 30).mean() > 0.02
    grabs = found[3]["grabs"]  # the back light alone: less light than both, and AO shows where it lights
    both, on, off, ao = (pixels(grabs[k]) for k in ("on", "back on", "back off", "ao"))
    assert on[..., :3].sum() < 0.9 * both[..., :3].sum()
    lit = (ao[..., 3] > 0) & (off[..., :3].sum(axis=2) > 60)  # faces the back light reaches
    dark = lit & (ao[..., 0] < 180)
    assert dark.sum() > 100 and (np.abs(on - off)[..., :3].sum(axis=2)[dark] > 6).mean() > 0.95
    same, other = (pixels(page["grabs"]["heat"]) for page in found[:2])
    assert (same[..., 3] > 0).sum() > 2000 and same[same[..., 3] > 0][:, :3].max() <= 2  # itself: black
    assert (other[other[..., 3] > 0][:, :3].max(axis=1) > 40).mean() > 0.01  # another bake: it shows
    for code, err, seconds in stopped:  # Ctrl-C: a prompt, clean stop
        assert code == 0 and "Traceback" not in err and "stopped" in err and seconds < 10, (code, err[-2000:])
