"""What aobake wrote into a glTF, marked in its ``extras``, so that a re-bake replaces its own AO.

A file aobake baked may be baked again: an artist re-bakes after a change, or lays a low-poly out with a
first bake and then bakes the high-poly onto it.  Multiplying the new AO into the old (what
``--existing-occlusion multiply`` does with an artist's map) would darken it twice.  So aobake marks:

- **the occlusion maps it wires** (each material's ``occlusionTexture.extras.aobake``, per material,
  since one atlas may serve several): ``{"occlusion": "baked"}``, or, where an artist's occlusion map was
  multiplied in, ``{"occlusion": "multiplied", "artist": {"index": t, "texCoord": k, "strength": s}}``,
  the artist's own occlusionTexture, which stays in the file; ``"layout": "generated"`` beside either
  where the map lies on a layout aobake generated (an atlas, which a re-bake finds again:
  ``generated_atlases``);
- **the vertex colours it writes** (``primitive.extras.aobake``): ``{"COLOR_0": "baked"}``, or
  ``{"COLOR_0": "multiplied", "original": "COLOR_n"}``, the set where the file's own colours were kept.

On a re-bake, ``artist_occlusion`` gives the occlusion map to multiply: none where the map is aobake's
own AO (it is replaced), the artist's original where aobake multiplied into one (the new AO goes into
the artist's map again, never into the old product), and any other map as it is.  ``own_colors`` does
the same for COLOR_0.  A mark that names what is not in the file is ignored (the map is taken as the
artist's), with a warning from the caller.
"""

from __future__ import annotations

import pygltflib

MARK = "aobake"


def marked(info: pygltflib.OcclusionTextureInfo, artist: pygltflib.OcclusionTextureInfo | None = None,
           generated: bool = False):
    """``info`` (a material's new occlusionTexture) marked as AO aobake wrote; ``artist``: the artist's
    occlusionTexture that was multiplied into it; ``generated``: on a layout aobake generated (an atlas)."""
    mark = {"occlusion": "baked"}
    if artist is not None:
        mark = {"occlusion": "multiplied",
                "artist": {"index": int(artist.index), "texCoord": int(artist.texCoord or 0),
                           "strength": 1.0 if artist.strength is None else float(artist.strength)}}
    if generated:
        mark["layout"] = "generated"
    info.extras = {**(info.extras or {}), MARK: mark}
    return info


def generated_atlases(doc) -> dict[int, tuple[int, int]]:
    """{material: (texture, TEXCOORD set)} of the materials whose occlusion map is a layout aobake generated
    in an earlier bake (an atlas): marked so, or one AO texture aobake wired into several materials (files
    marked before the layout was)."""
    if doc is None:
        return {}
    own = {m: material.occlusionTexture for m, material in enumerate(doc.gltf.materials)
           if occlusion_mark(material.occlusionTexture) is not None}
    shared: dict[int, int] = {}
    for info in own.values():
        shared[info.index] = shared.get(info.index, 0) + 1
    return {m: (int(info.index), int(info.texCoord or 0)) for m, info in own.items()
            if occlusion_mark(info).get("layout") == "generated" or shared[info.index] > 1}


def artist_occlusion(doc, info: pygltflib.OcclusionTextureInfo | None):
    """The artist's occlusionTexture behind a material's ``info``: None where it is aobake's own AO, the
    recorded original where aobake multiplied into one, else ``info`` itself."""
    mark = occlusion_mark(info)
    if mark is None:
        return info
    if mark["occlusion"] == "baked":
        return None
    artist = mark.get("artist") if isinstance(mark.get("artist"), dict) else {}
    index = artist.get("index")
    if not isinstance(index, int) or not 0 <= index < len(doc.gltf.textures) or index == info.index:
        return info  # a mark that names no other texture of this file: the map is taken as it is
    return pygltflib.OcclusionTextureInfo(index=index, texCoord=int(artist.get("texCoord", 0)),
                                          strength=float(artist.get("strength", 1.0)))


def occlusion_mark(info) -> dict | None:
    """aobake's mark on a material's occlusionTexture ``info``, or None (none there, or not aobake's)."""
    mark = (getattr(info, "extras", None) or {}).get(MARK) if info is not None else None
    return mark if isinstance(mark, dict) and mark.get("occlusion") in ("baked", "multiplied") else None


def mark_colors(prim: pygltflib.Primitive, original: str | None = None) -> None:
    """Mark ``prim``'s COLOR_0 as AO aobake wrote; ``original``: the set the file's own colours went to."""
    mark = {"COLOR_0": "baked"} if original is None else {"COLOR_0": "multiplied", "original": original}
    prim.extras = {**(prim.extras or {}), MARK: mark}


def own_colors(prim: pygltflib.Primitive) -> tuple[bool, str | None]:
    """(COLOR_0 is aobake's AO, the set holding the file's own colours it was multiplied into, or None)."""
    mark = (prim.extras or {}).get(MARK)
    if not isinstance(mark, dict) or mark.get("COLOR_0") not in ("baked", "multiplied"):
        return False, None
    original = mark.get("original") if mark.get("COLOR_0") == "multiplied" else None
    if original is not None and getattr(prim.attributes, str(original), None) is None:
        return False, None  # the colours it names are gone: COLOR_0 is taken as the file's own
    return True, original


def restore_colors(prim: pygltflib.Primitive) -> bool:
    """Undo aobake's vertex AO in ``prim``'s COLOR_0 (a texture bake replacing a vertex bake): the file's own
    colours back in COLOR_0, or none where it had none.  Whether there was any to undo."""
    own, original = own_colors(prim)
    if not own:
        return False
    attrs = prim.attributes
    attrs.COLOR_0 = getattr(attrs, original) if original else None
    if original:
        setattr(attrs, original, None)
    prim.extras = {k: v for k, v in (prim.extras or {}).items() if k != MARK}
    return True


def restore_occlusion(doc, material: int) -> bool:
    """Undo aobake's AO map on ``material`` (a vertex bake replacing a texture bake): the artist's
    occlusionTexture back, or none.  Whether there was any to undo."""
    info = doc.gltf.materials[material].occlusionTexture
    if occlusion_mark(info) is None:
        return False
    doc.gltf.materials[material].occlusionTexture = artist_occlusion(doc, info)
    return True
