"""The Blender add-on (blender_addon/aobake_blender), headless in CI's Blender: its operator bakes a shipped
sample with the aobake command and puts the result back on the user's own objects; its View button opens
each bake in ``aobake view``."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from conftest import ROOT, blender


def test_the_addon_bakes_onto_the_users_objects(tmp_path):
    out = tmp_path / "addon.json"
    command = f"{sys.executable} {ROOT / 'cli.py'}"
    run = subprocess.run([blender(), "-b", "--factory-startup", "--python-exit-code", "9", "--python",
                          str(ROOT / "tests" / "blender" / "addon_bake.py"), "--", str(ROOT / "blender_addon"),
                          command, str(ROOT / "samples" / "blocks.glb"), str(out)],
                         capture_output=True, text=True, timeout=600,
                         env={**os.environ, "BROWSER": "true"})  # the viewer's browser: a no-op here
    assert run.returncode == 0 and out.is_file(), run.stdout[-3000:] + run.stderr[-3000:]
    found = json.loads(out.read_text())
    assert found["vertex"] and found["meshes"]
    for name, mesh in found["meshes"].items():  # a corner colour attribute on every mesh, AO in it
        assert mesh["domain"] == "CORNER" and mesh["values"] == mesh["loops"], name
        assert 0 <= mesh["min"] <= mesh["max"] <= 1
    assert min(m["min"] for m in found["meshes"].values()) < 0.6  # the blocks occlude each other
    assert found["texture"] and found["materials"]
    for name, material in found["materials"].items():  # the map on the material, packed into the .blend
        assert material["image"] and material["size"] == [64, 64] and material["packed"], name
        assert 0 <= material["min"] < 0.9 and material["max"] <= 1
    assert found["maps"]  # --maps ao,bent-normal,thickness --normal-format directx, passed on
    for name, material in found["materials"].items():
        thickness, bent = material["aobake thickness"], material["aobake bent normal"]
        assert thickness["size"] == bent["size"] == [64, 64] and thickness["packed"] and bent["packed"], name
        assert thickness["file"].endswith("_thickness.png") and bent["file"].endswith("_bent.png")
        assert max(thickness["red"]) > 0 and len(set(bent["green"])) > 1  # (baked maps, not blank images)
    for kind, ending in (("vertex", "baked.glb"), ("texture", "report.json")):  # View: the last bake
        view = found[f"view_{kind}"]
        assert view["done"] and view["args"][-2:] == ["view", view["args"][-1]], view
        assert view["args"][-1].endswith(ending) and view["url"] and view["html"] and view["page"] > 10000, view
    assert found["first_stopped"] == 0 and found["last_stopped"] == 0  # each viewer ended (Ctrl-C's signal)
    assert "gone.glb: no such file" in found["view_error"], found["view_error"]  # the command's error, said
