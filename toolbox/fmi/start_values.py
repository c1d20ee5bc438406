"""FMUs with new parameter defaults: how a fitted or synthesized parameter set travels with
the model to another tool.

FMI importers need not apply the start values of a modelDescription.xml (fmpy and libcosim
set only the values they are given), so editing the XML alone would leave the FMU's own
defaults unchanged. The FMU is therefore rebuilt from its model with the new defaults baked
into the C tables and the XML alike (:func:`toolbox.fmi.build.fmu_with_start_values`, whose
builds are cached), and copied to where the caller wants it.
"""

import shutil
from pathlib import Path

from toolbox.errors import UserError
from toolbox.fmi.build import fmu_with_start_values
from toolbox.io import atomic_path


def set_start_values(src, dst, values):
    """Write to ``dst`` the FMU ``src`` (built by tics) with ``values`` (parameter name ->
    value) as its parameters' defaults; returns ``dst``.

    Raises
    ------
    UserError
        For a ``src`` that is not a build of a current tics model, a name that is not a
        parameter, or a value outside its range.
    """
    found = fmu_with_start_values(src, dict(values))
    if found is None:
        raise UserError(f"{src}: not an FMU built by tics from a current model; its defaults "
                        "are compiled into its binary and cannot be changed")
    built, _ = found
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(dst) as tmp:
        shutil.copyfile(built.path, tmp)
    return dst
