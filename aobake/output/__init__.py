"""The write stage: per-vertex AO or AO textures into glTF (or PLY), committed atomically."""
