"""``aobake view``: a baked glTF in a web viewer on the user's machine (viser: a three.js client served from
its own wheel, a scene and GUI controls driven from here).

read (``surfaces``: the views as arrays) -> encode (``glb``) -> the viewer's scene, again whenever a control
changes what is shown.  The lights are the calcAO demo's: the sky, a hemisphere light from the up axis
(``0.5 + 0.5 n.up``, no light from the ground), and the back light, a directional light opposite the key
light, horizontal (``tools.preview``'s).  The GUI (every control: docs/cli.md#aobake-view-file):

- show: lit | AO alone | bent normal | thickness (the maps where the bake wrote them);
- AO (lit: base colour times AO, or alone), sky light, back light, wireframe;
- with a second bake: compare (side by side | split | |difference|), split at, heat scale, and the
  heat map's legend and figures.
"""

from __future__ import annotations

import contextlib
import io
import math
import threading
import time
from pathlib import Path

import numpy as np

from aobake.core.errors import LoadError, SettingsError
from aobake.tools.mapview import map_sources
from aobake.tools.preview import BACK_COLOR, KEY_AZIMUTH, SKY_COLOR, VIEWS, direction, read_look
from aobake.tools.view import glb
from aobake.tools.view.report import read_report
from aobake.tools.view.surfaces import (HEAT_SCALE, SHOWS, beside_offset, blank, check_same_model,
                                        check_viewable, clip, difference, heat_surfaces, legend, shifted, surfaces)

COMPARES = ("side by side", "split", "|difference|")
INSTALL = 'pip install "aobake[view]"  (or, from a checkout: pip install -e ".[view]")'
LIGHT = math.pi  # a light of intensity pi: three.js's Lambert term (albedo / pi) times it is albedo x cosine


def read_view(path: Path):
    """The ``Look`` of a baked glTF (or of a map alone, through its bake's ``--report`` JSON), or
    ``LoadError`` naming the file (missing, not glTF, no AO)."""
    path = Path(path)
    if not path.is_file():
        raise LoadError(f"{path}: no such file")
    if path.suffix.lower() not in (".glb", ".gltf", ".json"):
        raise LoadError(f"{path}: aobake view shows glTF (.glb, .gltf), or a map alone through its bake's "
                        f"--report JSON; preview other files with aobake preview")
    look = read_report(path) if path.suffix.lower() == ".json" else read_look(path)
    check_viewable(look)
    return look


class Viewer:
    """The scene and GUI of one ``aobake view``: ``show()`` puts what the controls say into the scene."""

    def __init__(self, server, look, other=None, up=(0.0, 1.0, 0.0)):
        self.server, self.look, self.other = server, look, other
        self.up = np.asarray(up, np.float64) / np.linalg.norm(up)
        lo, hi = look.scene.vertices.min(axis=0), look.scene.vertices.max(axis=0)
        self.centre, self.size = (lo + hi) / 2, float(np.linalg.norm(hi - lo))
        self.beside = beside_offset(look, self.up)
        self.lock = threading.Lock()
        self.cache: dict = {}  # what was made once: each view's surfaces and GLB, the difference
        self._lights()
        self._gui()
        self.show()

    def _lights(self):
        scene = self.server.scene
        scene.configure_environment_map(None)  # only the demo's two lights: no image-based light
        scene.configure_default_lights(False)
        scene.set_up_direction(tuple(self.up))
        rgb = lambda c: tuple(int(round(255 * x)) for x in c)  # noqa: E731
        self.sky = scene.add_light_hemisphere("/sky", sky_color=rgb(SKY_COLOR), ground_color=(0, 0, 0),
                                              intensity=LIGHT, position=tuple(self.up))
        back = direction(math.radians(KEY_AZIMUTH + 180), 0.0, self.up)
        self.back = scene.add_light_directional("/back", color=rgb(BACK_COLOR), intensity=LIGHT,
                                                position=tuple(back * self.size))

    def _gui(self):
        gui = self.server.gui
        # a viewport's dark grey; no share button (it would open a tunnel off this machine)
        gui.configure_theme(dark_mode=True, show_logo=False, show_share_button=False)
        names = f"**{self.look.scene.source.name}**"
        if self.other is not None:
            names += f" vs **{self.other.scene.source.name}**"
        gui.add_markdown(f"{names}: AO from {', '.join(self.look.sources())}")
        shows = [s for s in SHOWS if s in ("lit", "AO alone") or self._has(s)]
        self.shown = gui.add_dropdown("show", shows, initial_value="lit",
                                      hint="lit: the lights on base colour; AO alone: the AO as stored; maps as stored")
        self.ao = gui.add_checkbox("AO", True, hint="lit: base colour times AO (on) or base colour alone (off)")
        self.sky_on = gui.add_checkbox("sky light", True, hint="the calcAO demo's sky: 0.5 + 0.5 n.up")
        self.back_on = gui.add_checkbox("back light", True, hint="the demo's back light, opposite its key light")
        self.wire = gui.add_checkbox("wireframe", False, hint="the triangles' edges over the view")
        controls = [self.shown, self.ao, self.sky_on, self.back_on, self.wire]
        if self.other is not None:
            self.compare = gui.add_dropdown("compare", COMPARES, initial_value="side by side",
                                            hint="the second bake beside the first, split with it, or the difference")
            self.split = gui.add_slider("split at", 0.0, 1.0, 0.01, 0.5, hint="left: this file; right: --compare")
            self.scale = gui.add_slider("heat scale", 0.01, 1.0, 0.01, HEAT_SCALE, hint="|dAO| shown white")
            self.legend = gui.add_image(glb.as_shown(legend(HEAT_SCALE)),
                                        label="|dAO|: 0 (black) to the heat scale (white)")
            self.figures = gui.add_markdown("|dAO|: mean, p99 and max with the difference")
            controls += [self.compare, self.split, self.scale]
        for control in controls:
            control.on_update(lambda _: self.show())
        if self.other is not None:
            self.compare.on_update(self._reframe)

    def _reframe(self, _event=None):
        """A new layout, framed anew in every browser: the pair beside each other, or the one model."""
        for client in self.server.get_clients().values():
            self.frame(client.camera)

    def _has(self, show: str) -> bool:
        """The file has the map ``show`` names (``bent normal``, ``thickness``)."""
        try:
            map_sources(self.look, show.replace(" ", "-"))
        except SettingsError:
            return False
        return True

    @staticmethod
    def _surfaces(look, show: str, ao: bool):
        """``surfaces``, or None where ``look`` has not got the map ``show`` names."""
        try:
            return surfaces(look, show, ao)
        except SettingsError:
            return None

    def _glb(self, key, make) -> bytes:
        """The GLB of one view, made once (a view shown again is sent again, not made again)."""
        if key not in self.cache:
            self.cache[key] = glb.encode(make(), -self.centre)
        return self.cache[key]

    def _view(self, look, show: str, ao: bool):
        """``look``'s surfaces in view ``show`` (made once); a bake without that map, in grey."""
        key = ("surfaces", id(look), show, ao)
        if key not in self.cache:
            self.cache[key] = self._surfaces(look, show, ao) or blank(look)
        return self.cache[key]

    def _difference(self):
        """The two bakes' difference (made once, when first shown), its figures under the legend."""
        if "difference" not in self.cache:
            found = self.cache["difference"] = difference(self.look, self.other)
            self.figures.content = f"|dAO| mean {found.mean:.4f}, p99 {found.p99:.4f}, max {found.max:.4f}"
        return self.cache["difference"]

    def show(self):
        """Put what the controls say into the scene: the file's view, and the second bake's."""
        with self.lock:
            show, ao = self.shown.value, self.ao.value
            self.sky.visible, self.back.visible = self.sky_on.value, self.back_on.value
            mode = self.compare.value if self.other is not None else None
            self.ao.disabled = show != "lit" or mode == "|difference|"
            self.shown.disabled = self.sky_on.disabled = self.back_on.disabled = mode == "|difference|"
            self._wireframe(self.wire.value, mode)
            if mode is not None:
                self.split.visible = mode == "split"
                self.scale.visible = self.legend.visible = self.figures.visible = mode == "|difference|"
                self._mark_split(mode == "split")
            scene = self.server.scene
            if mode == "|difference|":
                scale = float(self.scale.value)
                self.legend.image = glb.as_shown(legend(scale))
                scene.add_glb("/bake", self._glb(("heat", scale), lambda: heat_surfaces(self._difference(), scale)))
                scene.add_glb("/other", glb.encode([]), visible=False)
                return
            mine = self._glb(("mine", show, ao), lambda: self._view(self.look, show, ao))
            if mode is None:
                scene.add_glb("/bake", mine)
                return
            if mode == "side by side":
                scene.add_glb("/bake", mine)
                scene.add_glb("/other", self._glb(("theirs", show, ao), lambda: [
                    shifted(s, self.beside) for s in self._view(self.other, show, ao)]))
                return
            axis, at = self._split_plane()
            for name, look, below in (("/bake", self.look, True), ("/other", self.other, False)):
                cut = [clip(s, axis, at, below) for s in self._view(look, show, ao)]
                scene.add_glb(name, glb.encode(cut, -self.centre))

    def _wireframe(self, shown: bool, mode: str | None):
        """The triangles' edges (each once, a pixel wide), the second bake's beside it side by side; or none."""
        if "edges" not in self.cache and shown:
            faces = self.look.scene.faces
            edges = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1),
                              axis=0)
            self.cache["edges"] = self.look.scene.vertices[edges] - self.centre
        segments = self.cache.get("edges", np.zeros((0, 2, 3))) if shown else np.zeros((0, 2, 3))
        if shown and mode == "side by side":
            segments = np.concatenate([segments, segments + self.beside])
        self.server.scene.add_line_segments("/wireframe", segments, (40, 40, 40), thickness=1.0,
                                            thickness_units="screen", visible=shown)

    def _split_plane(self) -> tuple[int, float]:
        """(axis, world coordinate) of the split: across the axis the pair stands along, ``split at`` of the
        way over the model."""
        axis = int(np.argmax(np.abs(self.beside)))
        lo, hi = self.look.scene.vertices[:, axis].min(), self.look.scene.vertices[:, axis].max()
        return axis, float(lo + float(self.split.value) * (hi - lo))

    def _mark_split(self, shown: bool):
        """The split plane's outline across the model's bounds (yellow), or none."""
        if not shown:
            self.server.scene.add_line_segments("/split", np.zeros((0, 2, 3)), (255, 200, 0), visible=False)
            return
        axis, at = self._split_plane()
        lo, hi = self.look.scene.vertices.min(axis=0), self.look.scene.vertices.max(axis=0)
        a, b = (i for i in range(3) if i != axis)
        corners = np.zeros((4, 3))
        corners[:, axis] = at
        corners[:, a] = [lo[a], hi[a], hi[a], lo[a]]
        corners[:, b] = [lo[b], lo[b], hi[b], hi[b]]
        corners -= self.centre
        self.server.scene.add_line_segments("/split", np.stack([corners, np.roll(corners, -1, axis=0)], axis=1),
                                            (255, 200, 0), thickness=2e-3 * self.size)

    def frame(self, camera):
        """Point ``camera`` (the server's initial camera, every new client's) at the model, from the
        preview's front view."""
        toward = direction(*(math.radians(a) for a in VIEWS["front"]), self.up)
        pair = self.other is not None and self.compare.value == "side by side"
        target = self.beside / 2 if pair else np.zeros(3)
        span = max(self.size + (float(np.linalg.norm(self.beside)) if pair else 0.0), 1e-12)
        if hasattr(camera, "up_direction"):  # a client's camera
            camera.up_direction = tuple(self.up)
        else:
            camera.up = tuple(self.up)
        camera.look_at = tuple(target)
        camera.position = tuple(target + toward * 0.6 * span / math.tan(camera.fov / 2))  # the span fills the view
        camera.near, camera.far = 1e-3 * span, 100 * span


def serve(path: Path, compare: Path | None = None, *, host: str = "127.0.0.1", port: int = 8080,
          open_browser: bool = True, up=(0.0, 1.0, 0.0), echo=print) -> int:
    """Serve ``path`` (and ``compare`` beside it) until Ctrl-C; returns the exit code (0).  Every input is
    read, and checked, before anything is served."""
    look = read_view(path)
    other = read_view(compare) if compare is not None else None
    if other is not None:
        check_same_model(look, other)
    try:
        import viser
    except ImportError:
        raise SettingsError(f"aobake view needs viser, the web viewer it runs on: {INSTALL}") from None
    with contextlib.redirect_stdout(io.StringIO()):  # viser's own banner: we print the one line below
        server = viser.ViserServer(host=host, port=port, verbose=False)
    try:
        viewer = Viewer(server, look, other, up)
        viewer.frame(server.initial_camera)
        shown = "localhost" if host in ("0.0.0.0", "::", "") else host
        url = f"http://{shown}:{server.get_port()}"
        if port and server.get_port() != port:
            echo(f"aobake view: port {port} is taken: serving on {server.get_port()}")
        echo(f"aobake view: {url} ({Path(path).name}{f' vs {Path(compare).name}' if compare else ''}); "
             f"Ctrl-C stops")
        if open_browser:
            import webbrowser

            webbrowser.open(url)
        while True:
            time.sleep(0.25)
    except KeyboardInterrupt:
        return 0
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
