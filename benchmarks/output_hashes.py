"""SHA-256 of every file aobake writes for every asset in ../shared/assets, vertex and texture bakes.

    python benchmarks/output_hashes.py > before.tsv              # this checkout
    python benchmarks/output_hashes.py --src /path/to/checkout   # another checkout, same assets
    python benchmarks/output_hashes.py --bakes vertex-ply,texture-exr-gltf   # the other output kinds
    python benchmarks/output_hashes.py --compare before.tsv after.tsv

A refactor that must not change behaviour is checked by running it before and after: every line
(asset, bake, output file, hash) must be the same.  Each bake is a fresh process (``python -m aobake``,
or ``aobake.cli`` in an older checkout), default settings: per vertex into .glb and .ply, textures into
.glb and (EXR, 16-bit PNG) into .gltf; texture bakes at ``--texture 256`` keep the run to minutes.
A bake that fails is recorded with its exit code (the same failure before and after is also
"unchanged").
"""

from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT.parent / "shared" / "assets"
SUFFIXES = (".gltf", ".glb", ".obj", ".ply", ".stl", ".off")
# name: (output file, flags)
BAKES = {
    "vertex": ("baked.glb", []),
    "texture": ("baked.glb", ["--texture", "256"]),
    "vertex-ply": ("baked.ply", []),
    "texture-exr-gltf": ("baked.gltf", ["--texture", "256", "--format", "exr", "--bit-depth", "16"]),
}


def entry_module(src: Path) -> str:
    """The module that runs the command line in checkout ``src``."""
    return "aobake" if (src / "aobake" / "__main__.py").exists() else "aobake.cli"


def digest(path: Path) -> str:
    """SHA-256 of the file; of an EXR's header attributes and pixels, without the DateTime that
    OpenImageIO stamped into aobake's EXRs before they were made reproducible (a time, not a result)."""
    if path.suffix.lower() != ".exr":
        return hashlib.sha256(path.read_bytes()).hexdigest()
    import OpenImageIO as oiio

    image = oiio.ImageInput.open(str(path))
    spec = image.spec()
    pixels = image.read_image(oiio.FLOAT)
    image.close()
    header = sorted((a.name, str(a.value)) for a in spec.extra_attribs if a.name != "DateTime")
    head = repr((spec.width, spec.height, tuple(spec.channelnames), header)).encode()
    return "exr:" + hashlib.sha256(head + pixels.tobytes()).hexdigest()


def hashes(src: Path, assets: Path, bakes: list[str]) -> list[tuple[str, str, str, str]]:
    rows = []
    files = sorted(p for p in assets.rglob("*") if p.suffix.lower() in SUFFIXES)
    for path in files:
        name = path.relative_to(assets).as_posix()
        for bake in bakes:
            output, args = BAKES[bake]
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp) / "out" / output
                out.parent.mkdir()
                cmd = [sys.executable, "-m", entry_module(src), "bake", str(path), str(out), *args, "-q"]
                done = subprocess.run(cmd, cwd=src, capture_output=True, text=True)
                if done.returncode:
                    rows.append((name, bake, "(exit)", str(done.returncode)))
                    continue
                for written in sorted(p for p in out.parent.rglob("*") if p.is_file()):
                    rows.append((name, bake, written.relative_to(out.parent).as_posix(), digest(written)))
            print("\t".join(rows[-1]), file=sys.stderr, flush=True)
    return rows


def compare(before: Path, after: Path) -> int:
    a, b = before.read_text().splitlines(), after.read_text().splitlines()
    differ = sorted(set(a) ^ set(b))
    for line in differ:
        print(("-" if line in a else "+") + " " + line)
    print(f"{len(a)} outputs before, {len(b)} after, {len(differ)} lines differ")
    return 1 if differ else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--src", type=Path, default=ROOT, help="the checkout to run (default: this one)")
    parser.add_argument("--assets", type=Path, default=ASSETS)
    parser.add_argument("--bakes", default="vertex,texture", help=f"comma-separated, of {', '.join(BAKES)}")
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    args = parser.parse_args()
    if args.compare:
        return compare(*args.compare)
    for row in hashes(args.src.resolve(), args.assets.resolve(), args.bakes.split(",")):
        print("\t".join(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
