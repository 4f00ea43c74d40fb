"""Which prims of a USD stage are drawn, and where: the walk behind `bake.scene.usd`.

A renderer's view of the stage, flattened to a list of `Drawn` prims (meshes, lights,
cameras), each with its world matrix and a unique name:

- instanceable prims are walked through their instance proxies (each instance's meshes
  placed by its own transform, named by the proxy path, `/set/chair_2/seat`);
- a `PointInstancer` places its prototypes' subtrees once per instance
  (`ComputeInstanceTransformsAtTime`, the prototype root's own transform included; masked
  and `invisibleIds` instances left out), named `INSTANCER[i]/PROTOTYPE/...`; what sits
  beneath an instancer is drawn only through it (its prototypes are not drawn in place);
- everything is flattened into world-space triangles: embreex (4.x) exposes triangle and
  element meshes only, no embree instance geometry, so a prototype is traced once per
  instance (its triangulation is made once: `Drawn.source` keys the reader's cache);
- purpose: `default` and `render` are drawn, `proxy` and `guide` are not (a final-frame
  renderer's choice); visibility `invisible` hides the prim and everything below it. Both
  are inherited, so the walk prunes at the prim that says so.

Prims that are drawn but not read (a `Cube`, `BasisCurves`, a `CylinderLight`, ...) are
returned by type, for the reader's one log line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Typed, drawable prims the reader turns into something; an imageable prim of any other
# type is reported as unsupported (grouping prims are not drawable and not reported).
READ_TYPES = ("Mesh", "Camera", "PointInstancer", "RectLight", "DiskLight", "SphereLight",
              "DistantLight", "DomeLight")
GROUP_TYPES = ("", "Xform", "Scope")
HIDDEN_PURPOSES = ("proxy", "guide")


@dataclass
class Drawn:
    prim: object  # Usd.Prim (an instance proxy, or a prim of a PointInstancer's prototype)
    matrix: np.ndarray  # 4x4 column-vector world matrix, in the stage's units and axes
    name: str  # unique: the prim path, or INSTANCER[i]/... for point instances
    source: str  # the prim the geometry comes from (the same for every instance of it)


def _hidden(prim, UsdGeom) -> bool:
    """Whether this prim itself says it is not drawn (its subtree inherits it)."""
    if not prim.IsA(UsdGeom.Imageable):
        return False
    im = UsdGeom.Imageable(prim)
    return (im.GetVisibilityAttr().Get() == UsdGeom.Tokens.invisible
            or im.GetPurposeAttr().Get() in HIDDEN_PURPOSES)


def _columns(gf_matrix) -> np.ndarray:
    """USD matrices act on row vectors: transpose to the project's column convention."""
    return np.array(gf_matrix, np.float64).T


@dataclass
class _Walk:
    """The walk's state, passed along (not closed over: closures calling each other would
    be a reference cycle holding the stage, and with it its layers, past the load)."""

    stage: object
    Usd: object
    UsdGeom: object
    cache: object
    drawn: list
    unsupported: dict


def walk(stage, Usd, UsdGeom) -> tuple[list[Drawn], dict[str, list[str]]]:
    """The drawn prims of `stage` in traversal order, and the unsupported ones by type."""
    w = _Walk(stage, Usd, UsdGeom, UsdGeom.XformCache(), [], {})
    _visit(w, stage.GetPseudoRoot(), None, None)
    return w.drawn, w.unsupported


def _visit(w: _Walk, root, instance, prefix):
    """Walk `root`'s subtree. World matrices: the stage's, or under a point instance
    `instance` times the transform relative to the prototype root (whose own transform is
    in `instance`: IncludeProtoXform). Names: the prim path, or `prefix` and the path below
    the prototype's parent."""
    UsdGeom = w.UsdGeom
    base = root.GetParent().GetPath() if prefix else None

    def place(prim):
        if instance is None:
            return _columns(w.cache.GetLocalToWorldTransform(prim))
        return instance @ _columns(w.cache.ComputeRelativeTransform(prim, root)[0])

    it = iter(w.Usd.PrimRange(root, w.Usd.TraverseInstanceProxies(w.Usd.PrimDefaultPredicate)))
    for prim in it:
        if _hidden(prim, UsdGeom):
            it.PruneChildren()
            continue
        kind = str(prim.GetTypeName())
        path = prim.GetPath()
        name = f"{prefix}/{path.MakeRelativePath(base)}" if prefix else str(path)
        if prim.IsA(UsdGeom.PointInstancer):
            _instances(w, UsdGeom.PointInstancer(prim), place(prim), name)
            it.PruneChildren()  # its prototypes are drawn through it, not in place
        elif kind in READ_TYPES:
            source = prim.GetPrimInPrototype() if prim.IsInstanceProxy() else prim
            w.drawn.append(Drawn(prim, place(prim), name, str(source.GetPath())))
        elif kind not in GROUP_TYPES and prim.IsA(UsdGeom.Imageable):
            w.unsupported.setdefault(kind, []).append(name)


def _instances(w: _Walk, pi, world, name):
    """Each unmasked instance of a PointInstancer: its prototype's subtree, placed."""
    PI = w.UsdGeom.PointInstancer
    protos = pi.GetPrototypesRel().GetForwardedTargets()
    time = w.Usd.TimeCode.Default()
    xforms = pi.ComputeInstanceTransformsAtTime(time, time, PI.IncludeProtoXform,
                                                PI.IgnoreMask) or []
    indices = pi.GetProtoIndicesAttr().Get() or []
    mask = pi.ComputeMaskAtTime(time) or [True] * len(indices)
    for i, (x, k) in enumerate(zip(xforms, indices, strict=False)):
        proto = w.stage.GetPrimAtPath(protos[k]) if 0 <= k < len(protos) else None
        if mask[i] and proto:
            _visit(w, proto, world @ _columns(x), f"{name}[{i}]")
