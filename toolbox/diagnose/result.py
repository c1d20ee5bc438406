"""The diagnosis as a typed result: :func:`diagnose_logs` runs
:func:`toolbox.diagnose.diagnosis.diagnose` and, with ``out``, writes its outputs
(:func:`toolbox.diagnose.report.write_outputs`); :class:`DiagnosisResult` holds what
``diagnosis.json`` holds (docs/diagnosis.md).
"""

import json
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class DiagnosisResult:
    """Outcome of :func:`diagnose_logs`.

    Attributes
    ----------
    log : str
        The log diagnosed.
    design : str
        Design name.
    cause : str
        The named cause (``none``, ``resolution``, ``backlash``, ..., ``unexplained``).
    joint : int or None
        The joint (1-based) the cause is on, None when it is not joint-specific.
    parameters : dict
        Fitted parameters of the cause [SI units].
    evidence : list of str
        One sentence per piece of evidence.
    gain : dict
        ``metric``, ``before``, ``after``, ``unit``: the residual before and after the fitted
        extension.
    report : str or None
        Path of ``report.html`` (None when nothing was written).
    data : dict
        The complete ``diagnosis.json`` content (:meth:`to_dict`).
    diagnosis : toolbox.diagnose.diagnosis.Diagnosis
        The in-memory diagnosis (residual tests, fits, plots).
    """

    log: str
    design: str
    cause: str
    joint: int | None
    parameters: dict
    evidence: list
    gain: dict
    report: str | None
    data: dict = field(repr=False)
    diagnosis: object = field(default=None, repr=False)

    def to_dict(self):
        """The ``diagnosis.json`` content (``tics diagnose --json``)."""
        return self.data

    def to_json(self, indent=2):
        """:meth:`to_dict` as JSON text."""
        return json.dumps(self.data, indent=indent, default=float)


def diagnose_logs(log, design, out=None):
    """Name what the nominal simulation of a design gets wrong in a measured log.

    Parameters
    ----------
    log : str or path
        The log (CSV or MATLAB, see docs/diagnosis.md "Logs").
    design : toolbox.design.Design or str or path
        The design the log was measured on, or its file / bundled name.
    out : str or path, optional
        Directory for ``diagnosis.json``, ``extended.toml``, the FMUs with the fitted
        parameters and ``report.html``; ``None`` writes nothing.

    Returns
    -------
    DiagnosisResult

    Raises
    ------
    UserError
        An unreadable log or design, naming the file and the field.
    """
    from toolbox.design import load_design
    from toolbox.diagnose.diagnosis import diagnose

    design = design if hasattr(design, "sections") else load_design(design)
    diag = diagnose(log, design)
    if out is not None:
        from toolbox.diagnose.report import write_outputs
        from toolbox.io import run_record

        # the outputs belong together: recorded as one run (docs/reliability.md)
        with run_record(out, "toolbox.diagnose_logs()"):
            data = write_outputs(diag, Path(out))
    else:
        data = {"log": str(diag.log), "design": diag.design.name, "cause": diag.cause,
                "joint": diag.joint, "parameters": diag.parameters,
                "candidates": diag.candidates, "evidence": diag.evidence, "gain": diag.gain,
                "extended_design": None, "extended_fmus": [], "report": None}
    return DiagnosisResult(str(data["log"]), data["design"], data["cause"], data["joint"],
                           data["parameters"], list(data["evidence"]), data["gain"],
                           data.get("report"), data, diag)
