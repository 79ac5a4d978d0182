"""The add-on's operators, one module per job, registered in order."""

from . import annotation_ops, io_ops, lens_ops, result_ops, solve_ops

modules = (annotation_ops, io_ops, lens_ops, result_ops, solve_ops)


def register():
    """Register every operator module."""
    for module in modules:
        module.register()


def unregister():
    """Unregister the operator modules in reverse order."""
    for module in reversed(modules):
        module.unregister()
