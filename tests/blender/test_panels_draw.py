"""The Solver panel draws only properties that exist (a misspelt name is only a console
error in Blender: nothing else would catch it)."""

from types import SimpleNamespace

import bpy


class _Layout:
    """Records ``prop`` calls; any other layout call returns another recorder."""

    def __init__(self, calls):
        self.calls = calls

    def prop(self, data, name, **kwargs):
        self.calls.append((data, name))

    def __getattr__(self, name):
        if name in ("active", "enabled", "use_property_split", "use_property_decorate", "alert"):
            return True
        return lambda *a, **k: _Layout(self.calls)


def test_solver_panel_props_exist(empty_scene):
    from videomocap.videomocap_addon import panels
    calls = []
    panel = SimpleNamespace(layout=_Layout(calls))
    panels.VIDEOMOCAP_PT_solver.draw(panel, SimpleNamespace(scene=bpy.context.scene))
    names = [n for _, n in calls]
    assert {"friction_mu", "use_physics", "physics_mode", "soft_contact_ends",
            "adaptive_smoothing"} <= set(names)
    for data, name in calls:
        assert name in data.bl_rna.properties, name
    settings = bpy.context.scene.videomocap
    assert settings.soft_contact_ends and settings.adaptive_smoothing       # on by default
