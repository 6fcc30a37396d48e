"""``aobake view``: a bake in a web viewer (``surfaces``: the views as arrays; ``glb``: as the GLB the viewer
loads; ``server``: the viewer itself, on viser)."""
