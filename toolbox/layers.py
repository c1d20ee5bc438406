"""The layer order of the package: which part of tics may import which.

:data:`LAYERS` lists the layers from the bottom up. A module of a layer imports only modules
of its own part or of lower layers; parts that share a layer are independent of each other.
Everything below ``bench`` and ``studies`` is the library; the benchmarks, the studies, the
demo, the commands and the CLI (:data:`APPLICATIONS`) sit on top and no library module
imports them. docs/design.md, "Layers", explains each part;
tests/test_layers.py checks the imports (``import``, ``from ... import``, and the
``"toolbox.x.y"`` names handed to :func:`importlib.import_module`, including those in
``fmus/*/model.toml``) against this list.

A part is a subpackage of ``toolbox`` or a module directly in it; ``api`` is
``toolbox/__init__.py`` (the public names).
"""

#: layers from the bottom up; each is a tuple of independent parts
LAYERS = (
    ("errors", "layers"),
    ("io", "resources", "validation"),
    ("report",),
    ("models",),
    ("design", "fmi"),
    ("analysis",),
    ("cosim",),
    ("systems",),
    ("synthesis", "diagnose", "sweep"),
    ("api",),
    ("bench", "studies"),
    ("demo",),
    ("commands",),
    ("cli",),
    ("__main__",),
)

#: the parts on top of the library: no library part imports them
APPLICATIONS = ("bench", "studies", "demo", "commands", "cli", "__main__")


def level(part):
    """Index of ``part`` in :data:`LAYERS` (0 is the bottom).

    Raises
    ------
    KeyError
        ``part`` is in no layer.
    """
    for i, parts in enumerate(LAYERS):
        if part in parts:
            return i
    raise KeyError(f"part: expected one of {[p for ps in LAYERS for p in ps]}, found {part!r}")


def may_import(importer, imported):
    """Whether part ``importer`` may import part ``imported``."""
    return importer == imported or level(imported) < level(importer)
