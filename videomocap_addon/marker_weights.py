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

__all__ = ["PROP", "weights_of", "replace_weights", "clear_actor"]


def weights_of(clip, actor, point):
    """``{frame: weight}`` stored for one actor's point (empty when none)."""
    store = clip.get(PROP)
    if store is None:
        return {}
    per_actor = store.get(actor)
    if per_actor is None:
        return {}
    per_point = per_actor.get(point)
    if per_point is None:
        return {}
    return {int(f): float(w) for f, w in per_point.items()}


def replace_weights(clip, actor, point, weights, frames=None):
    """Set the weights of one actor's point.

    Parameters
    ----------
    weights : dict of int to float
        New weights; entries of 1 are not stored (the default).
    frames : iterable of int, optional
        Frames whose old entries are dropped first; None drops them all.
    """
    old = weights_of(clip, actor, point)
    if frames is None:
        old = {}
    else:
        drop = set(int(f) for f in frames)
        old = {f: w for f, w in old.items() if f not in drop}
    old.update({int(f): float(w) for f, w in weights.items() if float(w) != 1.0})
    store = {k: dict(v) for k, v in (clip.get(PROP) or {}).items()}
    per_actor = {k: dict(v) for k, v in store.get(actor, {}).items()}
    if old:
        per_actor[point] = {str(f): w for f, w in sorted(old.items())}
    else:
        per_actor.pop(point, None)
    if per_actor:
        store[actor] = per_actor
    else:
        store.pop(actor, None)
    clip[PROP] = store


def clear_actor(clip, actor):
    """Forget every stored weight of an actor."""
    store = {k: dict(v) for k, v in (clip.get(PROP) or {}).items()}
    if store.pop(actor, None) is not None:
        clip[PROP] = store
