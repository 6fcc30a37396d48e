"""Opening a USD stage through usd-core: composition errors as ``LoadError``s naming the layer, variant
selections made in the session layer, and the selections the stage was composed with."""

from __future__ import annotations

import re
from pathlib import Path

from aobake.core.errors import LoadError

INSTALL = "pip install 'aobake[usd]' (usd-core)"


def pxr_modules():
    """usd-core's modules, or a ``LoadError`` saying how to install them."""
    try:
        from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdShade, UsdSkel, Vt  # noqa: F401 (all there)
    except ImportError:
        return None
    import pxr

    return pxr


def tf_message(exc: Exception) -> str:
    """The messages of a ``Tf.ErrorException``, without the C++ locations."""
    found = re.findall(r"(?:^|\n)\s*Error in '[^']*' at line \d+ in file [^:]+ : '(.*?)'(?=\n|$)", str(exc), re.S)
    return "; ".join(m.strip() for m in found) or str(exc).strip()


def open_stage(path: Path, variants: dict[str, str] | None = None):
    """``path`` composed into a ``Usd.Stage`` (payloads loaded), or a ``LoadError`` naming the layer and the
    problem: a layer that can't be read, a composition error (a missing reference, a cycle)."""
    pxr = pxr_modules()
    if pxr is None:
        raise LoadError(f"{path}: reading USD needs Pixar's USD library: {INSTALL}")
    Sdf, Tf, Usd = pxr.Sdf, pxr.Tf, pxr.Usd
    if path.stat().st_size == 0:
        raise LoadError(f"{path}: the file is empty")
    try:
        layer = Sdf.Layer.FindOrOpen(str(path))
        if layer is None:
            raise LoadError(f"{path}: can't be read as USD")
        session = Sdf.Layer.CreateAnonymous("aobake-session.usda")
        stage = Usd.Stage.Open(layer, session, Usd.Stage.LoadAll)
    except Tf.ErrorException as exc:
        raise LoadError(f"{path}: can't be read as USD ({tf_message(exc)})") from None
    errors = stage.GetCompositionErrors()
    if errors:
        first = str(errors[0]).strip().replace("\n", " ")
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise LoadError(f"{path}: the stage does not compose: {first}{more}")
    if variants:
        _select_variants(stage, session, variants, path)
    return stage


def _select_variants(stage, session, variants: dict[str, str], path: Path) -> None:
    """``{set: selection}`` on every prim that has that variant set, authored in the session layer (the
    files are not touched); a set no prim has, or a selection it doesn't offer, is an error."""
    from pxr import Usd

    found: dict[str, int] = {name: 0 for name in variants}
    with Usd.EditContext(stage, session):
        changed = True
        while changed:  # a selection can bring in prims with variant sets of their own
            changed = False
            for prim in stage.Traverse(Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)):
                sets = prim.GetVariantSets()
                for name, choice in variants.items():
                    if not sets.HasVariantSet(name):
                        continue
                    vset = sets.GetVariantSet(name)
                    if choice not in vset.GetVariantNames():
                        raise LoadError(f"{path}: {prim.GetPath()} has no variant {choice!r} in its set {name!r} "
                                        f"(it has {', '.join(vset.GetVariantNames())})")
                    found[name] += 1
                    if vset.GetVariantSelection() != choice and not prim.IsInstanceProxy():
                        vset.SetVariantSelection(choice)
                        changed = True
    missing = [n for n, k in found.items() if not k]
    if missing:
        raise LoadError(f"{path}: no prim has a variant set named {', '.join(map(repr, missing))}")


def selections(stage) -> tuple[tuple[str, str, str], ...]:
    """Every variant selection of the composed stage: (prim path, set, selection)."""
    from pxr import Usd

    out = []
    for prim in stage.Traverse(Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)):
        sets = prim.GetVariantSets()
        for name in sets.GetNames():
            out.append((str(prim.GetPath()), name, sets.GetVariantSelection(name)))
    return tuple(out)
