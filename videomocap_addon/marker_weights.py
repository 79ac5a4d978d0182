"""The tracker's confidence of each tracked marker, kept with the clip.

A tracked position carries a confidence (the capture's observation ``weight``,
``solvers.tracking``), but a Blender marker has no field for it. The weights of
non-keyed markers are kept in one ID property of the movie clip,
``clip["videomocap_marker_weights"] = {actor: {point: {"frame": weight}}}``,
so Track Joints followed by Interpolate weighs the tracks exactly as Solve All
(which hands the tracker's file straight to the reconstruction) does. A weight
belongs to its marker only while the marker is not keyed: moving a marker in
the Clip Editor keys it, and the user's own placements weigh 1.

No bpy import: works on any ID-like mapping.
"""

PROP = "videomocap_marker_weights"

__all__ = ["PROP", "weights_of", "replace_weights"]


def weights_of(clip, actor, point):
    """``{frame: weight}`` stored for one actor's point (empty when none)."""
    per_point = (clip.get(PROP) or {}).get(actor, {}).get(point)
    if per_point is None:
        return {}
    return {int(f): float(w) for f, w in per_point.items()}


def replace_weights(clip, actor, weights, frames=None):
    """Set the weights of some of an actor's points, in one write of the property.

    Parameters
    ----------
    weights : dict of str to dict of int to float
        ``{point: {frame: weight}}``: the points whose weights are replaced (other
        points keep theirs); entries of 1 are not stored (the default).
    frames : iterable of int, optional
        For those points, only old entries at these frames are dropped first;
        None drops all of them.
    """
    drop = None if frames is None else set(int(f) for f in frames)
    store = {a: {p: dict(v) for p, v in pts.items()} for a, pts in (clip.get(PROP) or {}).items()}
    per_actor = store.get(actor, {})
    for point, new in weights.items():
        old = {} if drop is None else {f: w for f, w in per_actor.get(point, {}).items()
                                      if int(f) not in drop}
        old.update({str(int(f)): float(w) for f, w in new.items() if float(w) != 1.0})
        if old:
            per_actor[point] = dict(sorted(old.items(), key=lambda kv: int(kv[0])))
        else:
            per_actor.pop(point, None)
    if per_actor:
        store[actor] = per_actor
    else:
        store.pop(actor, None)
    clip[PROP] = store
