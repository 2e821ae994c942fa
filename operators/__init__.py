"""Operators: one module per user action, each a thin shell around ``blender/``.

Each module registers its own classes (and ``import_bvh`` its menu entry); the package's
``register()`` runs them in the order of ``modules``.
"""

from __future__ import annotations

from . import (
    bake,
    contacts,
    fit_path,
    follow_curve,
    import_bvh,
    marks,
    remove_path,
    reset_path,
)

modules = (import_bvh, fit_path, follow_curve, reset_path, bake, remove_path, contacts, marks)
