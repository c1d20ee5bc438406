"""SSP 1.0 export and import of a diagram, and runs of an archive in libcosim and ecos.

:func:`export_ssp` writes an ``.ssp`` archive (a zip): ``SystemStructure.ssd`` and
the FMUs in ``resources/``. The SSD is valid against the SSP 1.0 schema (tested with
pyssp-standard's XSD) and carries what the tools read (docs/cosim.md, "SSP"):

* the FMUs carry the blocks' parameter values as their own defaults (built again from their
  models with these start values, :func:`archive_fmus`): ``resources/<model>.fmu`` for
  blocks at the model's defaults, ``resources/<model>.<block>[.<block>..].fmu`` otherwise.
  A tool that applies no parameter set therefore runs the design as intended;
* one ``Component`` per FMU block, with its input and output connectors (type, and unit
  for Real connectors), the bound parameters as ``parameter`` connectors, and its parameter
  values as an inline ``ParameterBinding``. Every component's set has the same name,
  :data:`PARAMETER_SET`, so the archive holds **one** parameter set: libcosim and
  OMSimulator apply every inline binding, ecos only the set named in ``init(t0, name)``
  (:func:`run_ecos` names it unless told not to; either way ecos gets the same values);
* one ``Connection`` per diagram connection, with ``LinearTransformation`` and
  ``suppressUnitConversion`` when the connection has them;
* ``Units``: every connector unit with its SI base-unit exponents, factor and offset;
* the step size three ways: the OSP fixed-step algorithm in ``DefaultExperiment``'s
  annotations (libcosim), OMSimulator's ``FixedStepMaster`` in the system's annotations,
  and an OSP ``StepSizeHint`` per component (ecos);
* ``DefaultExperiment`` start and stop time.

Only FMU blocks can be exported: an in-process block raises a UserError naming it.

:func:`read_ssp` reads an archive (ours or another tool's) back into a
:class:`~toolbox.cosim.diagram.Diagram`: components, parameter values (inline or ``.ssv``
files), connections with their transformations, the step size and the default experiment.

:func:`run_libcosim` and :func:`run_ecos` run an archive in the peer tools and return the
traces as :class:`~toolbox.cosim.results.Results`. libcosimpy 0.0.6 notes (docs/fmus.md):
the time-series observer keeps 10000 samples unless told otherwise; the log level is set
to warning; ``from_ssp_file`` reads the step size from the archive.
"""

import re
import shutil
import tempfile
import time
import xml.etree.ElementTree as ET
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from toolbox.cosim.blocks import FmuBlock, communication_times
from toolbox.cosim.diagram import TYPES, Diagram
from toolbox.cosim.results import Results
from toolbox.errors import UserError
from toolbox.io import atomic_path

#: the one parameter set of an exported archive (ecos: ``init(t0, PARAMETER_SET)``)
PARAMETER_SET = "default"

URI = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
       "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
       "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
       "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
       "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"}
NS = " ".join(f'xmlns:{k}="{v}"' for k, v in URI.items())
GENERATION_TOOL = "tics 0.1.0 (toolbox.cosim.ssp)"


# ----------------------------------------------------------------------------- export
def _value(port, value):
    if port.type == "Integer":
        return f'<ssv:Integer value="{int(value)}"/>'
    if port.type == "Boolean":
        return f'<ssv:Boolean value="{"true" if value else "false"}"/>'
    if port.type == "String":
        return f"<ssv:String value={quoteattr(str(value))}/>"
    unit = f" unit={quoteattr(port.unit)}" if port.unit != "1" else ""
    return f'<ssv:Real value="{float(value)!r}"{unit}/>'


def _type(port):
    if port.type == "Real" and port.unit != "1":
        return f"<ssc:Real unit={quoteattr(port.unit)}/>"
    return f"<ssc:{port.type}/>"


def _component(b, source, dt):
    lines = [f'      <ssd:Component name={quoteattr(b.name)} '
             f'type="application/x-fmu-sharedlibrary" source={quoteattr(source)}>',
             '        <ssd:Connectors>']
    bound = [(k, b.parameter_ports[k]) for k in b.parameters]
    for kind, ports in (("input", b.inputs.values()), ("output", b.outputs.values()),
                        ("parameter", [p for _, p in bound])):
        for p in ports:
            if p.type in TYPES:
                lines.append(f'          <ssd:Connector name={quoteattr(p.name)} kind="{kind}">'
                             f'{_type(p)}</ssd:Connector>')
    lines.append('        </ssd:Connectors>')
    if b.parameters:
        lines += ['        <ssd:ParameterBindings>', '          <ssd:ParameterBinding>',
                  '            <ssd:ParameterValues>',
                  f'              <ssv:ParameterSet version="1.0" name="{PARAMETER_SET}">',
                  '                <ssv:Parameters>']
        for k, v in b.parameters.items():
            lines.append(f'                  <ssv:Parameter name={quoteattr(k)}>'
                         f'{_value(b.parameter_ports[k], v)}</ssv:Parameter>')
        lines += ['                </ssv:Parameters>', '              </ssv:ParameterSet>',
                  '            </ssd:ParameterValues>', '          </ssd:ParameterBinding>',
                  '        </ssd:ParameterBindings>']
    lines += ['        <ssd:Annotations>',
              '          <ssc:Annotation type="com.opensimulationplatform">'
              f'<osp:StepSizeHint value="{dt!r}"/></ssc:Annotation>',
              '        </ssd:Annotations>', '      </ssd:Component>']
    return lines


def _connection(c):
    sb, sp = c.source.split(".", 1)
    tb, tp = c.target.split(".", 1)
    attrs = (f'startElement={quoteattr(sb)} startConnector={quoteattr(sp)} '
             f'endElement={quoteattr(tb)} endConnector={quoteattr(tp)}')
    if c.suppress_unit_conversion:
        attrs += ' suppressUnitConversion="true"'
    if c.gain == 1.0 and c.offset == 0.0:
        return [f'      <ssd:Connection {attrs}/>']
    return [f'      <ssd:Connection {attrs}>',
            f'        <ssc:LinearTransformation factor="{c.gain!r}" offset="{c.offset!r}"/>',
            '      </ssd:Connection>']


def _units(diagram):
    units = {}
    for b in diagram.blocks.values():
        ports = list(b.inputs.values()) + list(b.outputs.values()) + \
            [b.parameter_ports[k] for k in b.parameters]
        for p in ports:
            if p.type == "Real" and p.unit != "1":
                d = p.unit_definition()
                if units.setdefault(p.unit, d) != d:
                    raise UserError(f"export-ssp: unit {p.unit!r} has two definitions "
                                    f"({units[p.unit]} and {d})")
    lines = []
    for name, d in sorted(units.items()):
        base = d.base_unit_xml()
        if base is None:
            raise UserError(f"export-ssp: unit {name!r} is not understood and its FMU gives "
                            "no definition; SSP needs its base units")
        lines.append(f'    <ssc:Unit name={quoteattr(name)}>{base}</ssc:Unit>')
    return ['  <ssd:Units>', *lines, '  </ssd:Units>'] if lines else []


def _check_fmu_blocks(diagram):
    for b in diagram.blocks.values():
        if b.kind != "fmu":
            raise UserError(f"export-ssp: block {b.name!r} is an in-process {b.kind} block; "
                            "only FMU blocks can be exported (use the FMU version)")


def system_structure(diagram, resources, stop_time=None, start_time=0.0):
    """The ``SystemStructure.ssd`` text.

    Parameters
    ----------
    diagram : Diagram
    resources : dict
        Block name -> archive path of its FMU (``resources/<model>.fmu``).
    stop_time : float, optional
        ``DefaultExperiment`` stop time [s].
    start_time : float, optional
        ``DefaultExperiment`` start time [s].
    """
    _check_fmu_blocks(diagram)
    dt = diagram.dt
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssd:SystemStructureDescription {NS} version="1.0" '
             f'name={quoteattr(diagram.name)} generationTool="{GENERATION_TOOL}">',
             f'  <ssd:System name={quoteattr(diagram.name)}>', '    <ssd:Elements>']
    for b in diagram.blocks.values():
        lines += _component(b, resources[b.name], dt)
    lines += ['    </ssd:Elements>']
    if diagram.connections:
        lines += ['    <ssd:Connections>']
        for c in diagram.connections:
            lines += _connection(c)
        lines += ['    </ssd:Connections>']
    lines += ['    <ssd:Annotations>',
              '      <ssc:Annotation type="org.openmodelica"><oms:Annotations>'
              '<oms:SimulationInformation>'
              f'<oms:FixedStepMaster description="oms-ma" stepSize="{dt!r}"/>'
              '</oms:SimulationInformation></oms:Annotations></ssc:Annotation>',
              '    </ssd:Annotations>', '  </ssd:System>']
    lines += _units(diagram)
    stop = f' stopTime="{float(stop_time)!r}"' if stop_time is not None else ""
    lines += [f'  <ssd:DefaultExperiment startTime="{float(start_time)!r}"{stop}>',
              '    <ssd:Annotations>',
              '      <ssc:Annotation type="com.opensimulationplatform">'
              f'<osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="{dt!r}"/></osp:Algorithm>'
              '</ssc:Annotation>',
              '    </ssd:Annotations>', '  </ssd:DefaultExperiment>',
              '</ssd:SystemStructureDescription>', '']
    return "\n".join(lines)


def _member(name):
    """A block name as part of a file name inside the archive."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", name)


def _with_block_defaults(blocks, workers):
    """:func:`~toolbox.fmi.build.fmu_with_start_values` of each block, two builds at a time
    and each FMU and set of values once (two blocks alike must not build one file twice)."""
    from toolbox.fmi.build import fmu_with_start_values

    def job(b):
        return str(Path(b.path).resolve()), repr(sorted(b.parameters.items()))

    jobs = {job(b): b for b in blocks}
    with ThreadPoolExecutor(max_workers=workers) as pool:
        done = dict(zip(jobs, pool.map(lambda b: fmu_with_start_values(b.path, b.parameters),
                                       jobs.values())))
    return [done[job(b)] for b in blocks]


def archive_fmus(diagram, workers=2):
    """Which FMU file each block of the diagram gets in an exported archive.

    A block whose FMU is a build of ours (:func:`toolbox.fmi.build.tics_build_of`) gets its
    model built with the block's parameter values as the FMU's own defaults
    (:func:`toolbox.fmi.build.fmu_with_start_values`), so that a tool applying no parameter
    set runs the design as intended. Blocks whose values are the model's defaults share
    ``resources/<model>.fmu``; blocks with other values get
    ``resources/<model>.<block>.fmu``, one file for blocks of one model with equal values
    (``resources/<model>.<block>.<block>.fmu``). Another exporter's FMU is copied as it is
    (``resources/<file name>``): its values travel in the parameter set only.

    Returns
    -------
    dict
        Block name -> ``(archive member, FMU file)``.
    """
    from toolbox.fmi.build import fmu_filename

    blocks = [b for b in diagram.blocks.values() if b.kind == "fmu"]
    built = _with_block_defaults(blocks, workers)
    # one entry per file: (its name in resources/, None when named after its blocks; the
    # blocks; the file). The plain builds of a model are one file wherever they came from
    groups = {}
    for b, found in zip(blocks, built):
        if found is None:
            key, name = Path(b.path).resolve(), Path(b.path).name
        elif found[1]:
            key, name = found[0].path.resolve(), None
        else:
            key, name = (b.model, b.fmi), fmu_filename(b.model, b.fmi)
        entry = groups.setdefault(key, (name, [], found[0].path if found else b.path))
        entry[1].append(b)
    out, files = {}, {}
    for name, members, src in groups.values():
        src = Path(src).resolve()
        if name is None:
            stem = Path(fmu_filename(members[0].model, members[0].fmi)).stem
            name = ".".join([stem, *(_member(b.name) for b in members)]) + ".fmu"
        member = f"resources/{name}"
        if member in files and files[member] != src:
            raise UserError(f"export-ssp: two different FMUs are named {name}")
        files[member] = src
        out.update({b.name: (member, src) for b in members})
    return out


def export_ssp(diagram, path, stop_time=None):
    """Write the diagram as an SSP 1.0 archive.

    The archive's FMUs carry the blocks' parameter values as their own defaults
    (:func:`archive_fmus`), and the SSD carries them as its one parameter set: a tool runs
    the design as intended whether it applies the set or not.

    Parameters
    ----------
    diagram : Diagram
        FMU blocks only.
    path : str or path
        The ``.ssp`` file (written atomically).
    stop_time : float, optional
        Stop time of the default experiment [s].

    Returns
    -------
    pathlib.Path

    Raises
    ------
    UserError
        An in-process block, a parameter value outside its range, a failed FMU build, or two
        different FMUs of one file name.
    """
    _check_fmu_blocks(diagram)
    fmus = archive_fmus(diagram)
    ssd = system_structure(diagram, {b: m for b, (m, _) in fmus.items()}, stop_time)
    path = Path(path)
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", ssd)
            for member, src in sorted(set(fmus.values())):
                z.write(src, member)
    return path


# ----------------------------------------------------------------------------- import
@dataclass
class Archive:
    """An SSP archive read by :func:`read_ssp`.

    Attributes
    ----------
    diagram : Diagram
        FMU blocks (paths inside ``folder``), parameter values, connections.
    start_time : float
        [s]
    stop_time : float or None
        [s], from ``DefaultExperiment``.
    folder : pathlib.Path
        Where the archive was extracted (the FMUs live there while it is in use).
    """

    diagram: Diagram
    start_time: float
    stop_time: float | None
    folder: Path


def _q(tag):
    prefix, name = tag.split(":")
    return f"{{{URI[prefix]}}}{name}"


class _Reader:
    """Reads one SSD, naming the file and the element in every error."""

    def __init__(self, ssp, folder):
        self.ssp, self.folder = ssp, Path(folder)
        self.where = f"{ssp}: SystemStructure.ssd"

    def fail(self, field, expected):
        raise UserError(f"{self.where}: {field}: {expected}")

    def parse(self, path, what):
        try:
            return ET.parse(path).getroot()
        except (ET.ParseError, OSError) as exc:
            raise UserError(f"{self.ssp}: {what}: cannot read ({exc})") from None

    def number(self, node, attr, field, default=None):
        text = node.get(attr)
        if text is None:
            return default
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not np.isfinite(value):
            self.fail(f"{field} {attr}", f"expected a finite number, found {text!r}")
        return value

    # -------------------------------------------------------------- the parts
    def system(self, root):
        if root.tag != _q("ssd:SystemStructureDescription"):
            self.fail("root", f"expected ssd:SystemStructureDescription, found {root.tag}")
        system = root.find(_q("ssd:System"))
        if system is None:
            self.fail("ssd:System", "missing")
        return system

    def step_size(self, root, system, blocks):
        """OSP fixed-step algorithm, OMSimulator's FixedStepMaster, or the FMUs' own step."""
        for node in root.iter(_q("osp:FixedStepAlgorithm")):
            return self.number(node, "baseStepSize", "osp:FixedStepAlgorithm")
        for node in system.iter(_q("oms:FixedStepMaster")):
            return self.number(node, "stepSize", "oms:FixedStepMaster")
        steps = {b.default_step for b in blocks if b.default_step}
        if len(steps) == 1:
            return steps.pop()
        self.fail("step size", "expected an osp:FixedStepAlgorithm or oms:FixedStepMaster "
                               "annotation, or FMUs that agree on their DefaultExperiment "
                               f"stepSize (found {sorted(steps) or 'none'})")

    def parameters(self, comp, name):
        """Parameter name -> (type, value) of a component's bindings (inline or .ssv)."""
        out = {}
        bindings = comp.find(_q("ssd:ParameterBindings"))
        for binding in [] if bindings is None else bindings.findall(_q("ssd:ParameterBinding")):
            if binding.get("prefix"):
                self.fail(f"component {name} ParameterBinding prefix",
                          "expected none (prefixed bindings are not supported)")
            inline = binding.find(_q("ssd:ParameterValues"))
            if inline is not None:
                pset = inline.find(_q("ssv:ParameterSet"))
            elif binding.get("source"):
                pset = self.parse(self.folder / binding.get("source"),
                                  f"parameter values {binding.get('source')}")
            else:
                pset = None
            if pset is None or pset.tag != _q("ssv:ParameterSet"):
                self.fail(f"component {name} ParameterBinding",
                          "expected inline ssv:ParameterSet values or a source .ssv file")
            for p in pset.iter(_q("ssv:Parameter")):
                out[p.get("name")] = self.parameter_value(p, name)
        return out

    def parameter_value(self, p, comp):
        field = f"component {comp} parameter {p.get('name')}"
        for kind in ("Real", "Integer", "Boolean", "String"):
            node = p.find(_q(f"ssv:{kind}"))
            if node is None:
                continue
            text = node.get("value")
            if text is None:
                self.fail(field, "expected a value attribute")
            if kind == "String":
                return text
            if kind == "Boolean":
                if text not in ("true", "false", "1", "0"):
                    self.fail(field, f"expected true or false, found {text!r}")
                return text in ("true", "1")
            value = self.number(node, "value", field)
            if kind == "Integer" and value != int(value):
                self.fail(field, f"expected an integer, found {text!r}")
            return int(value) if kind == "Integer" else value
        self.fail(field, "expected an ssv:Real, Integer, Boolean or String value")

    def component(self, comp):
        name, source = comp.get("name"), comp.get("source")
        if not name or not source:
            self.fail("ssd:Component", "expected name and source attributes")
        if comp.get("type", "application/x-fmu-sharedlibrary") != \
                "application/x-fmu-sharedlibrary":
            self.fail(f"component {name} type", "expected application/x-fmu-sharedlibrary, "
                                                 f"found {comp.get('type')!r}")
        path = (self.folder / source.removeprefix("./")).resolve()
        if self.folder.resolve() not in path.parents or not path.is_file():
            self.fail(f"component {name} source", f"expected an FMU inside the archive, "
                                                  f"found {source!r}")
        values = self.parameters(comp, name)
        block = FmuBlock.from_file(name, path)
        pars = {k: v for k, v in values.items() if k in block.parameter_ports}
        starts = {k: v for k, v in values.items() if k in block.inputs}
        unknown = sorted(set(values) - set(pars) - set(starts))
        if unknown:
            self.fail(f"component {name} parameter {unknown[0]}",
                      f"no such parameter or input in {Path(source).name}")
        block = FmuBlock.from_file(name, path, pars)
        for k, v in starts.items():
            block.inputs[k] = replace(block.inputs[k], start=v)
        self.check_connector_units(comp, block)
        block.default_step = _default_step(path)
        return block

    def check_connector_units(self, comp, block):
        """Connector units must be the FMU's own (the FMU's units are the ones used)."""
        connectors = comp.find(_q("ssd:Connectors"))
        for c in [] if connectors is None else connectors.findall(_q("ssd:Connector")):
            real = c.find(_q("ssc:Real"))
            port = block.inputs.get(c.get("name")) or block.outputs.get(c.get("name")) or \
                block.parameter_ports.get(c.get("name"))
            if real is not None and real.get("unit") and port is not None and \
                    real.get("unit") != port.unit:
                self.fail(f"component {block.name} connector {c.get('name')} unit",
                          f"expected the FMU's unit {port.unit!r}, found {real.get('unit')!r}")

    def connections(self, system, diagram):
        conns = system.find(_q("ssd:Connections"))
        for c in [] if conns is None else conns.findall(_q("ssd:Connection")):
            se, sc, ee, ec = (c.get(k) for k in ("startElement", "startConnector",
                                                 "endElement", "endConnector"))
            if not se or not ee:
                self.fail(f"connection {sc} -> {ec}", "expected startElement and endElement "
                                                      "(connectors of the system itself are "
                                                      "not supported)")
            lin = c.find(_q("ssc:LinearTransformation"))
            gain = 1.0 if lin is None else self.number(lin, "factor", "LinearTransformation", 1.0)
            offset = 0.0 if lin is None else self.number(lin, "offset", "LinearTransformation",
                                                         0.0)
            for other in ("BooleanMappingTransformation", "IntegerMappingTransformation",
                          "EnumerationMappingTransformation"):
                if c.find(_q(f"ssc:{other}")) is not None:
                    self.fail(f"connection {se}.{sc} -> {ee}.{ec}",
                              f"ssc:{other} is not supported")
            suppress = c.get("suppressUnitConversion", "false") in ("true", "1")
            diagram.connect(f"{se}.{sc}", f"{ee}.{ec}", gain=gain, offset=offset,
                            suppress_unit_conversion=suppress)


def _default_step(path):
    from toolbox.cosim.blocks import _read_description

    ex = _read_description(path).defaultExperiment
    return float(ex.stepSize) if ex is not None and ex.stepSize else None


def read_ssp(path, folder):
    """Read an SSP 1.0 archive (a ``.ssp`` zip or a folder with ``SystemStructure.ssd``).

    Parameters
    ----------
    path : str or path
    folder : str or path
        Where a zip is extracted; the diagram's FMUs are used from there.

    Returns
    -------
    Archive
        The diagram traces every output of every component.

    Raises
    ------
    UserError
        Naming the file and the element: not an SSP archive, a nested system, a component
        that is not an FMU inside the archive, an unknown parameter, an unsupported
        transformation, a wiring error, or no step size.
    """
    path, folder = Path(path), Path(folder)
    if path.is_dir():
        folder = path
    else:
        if not zipfile.is_zipfile(path):
            raise UserError(f"{path}: expected an SSP archive (a zip file with "
                            "SystemStructure.ssd)")
        with zipfile.ZipFile(path) as z:
            if "SystemStructure.ssd" not in z.namelist():
                raise UserError(f"{path}: no SystemStructure.ssd in the archive")
            z.extractall(folder)
    reader = _Reader(path, folder)
    root = reader.parse(folder / "SystemStructure.ssd", "SystemStructure.ssd")
    system = reader.system(root)
    elements = system.find(_q("ssd:Elements"))
    comps = [] if elements is None else list(elements)
    if any(e.tag == _q("ssd:System") for e in comps):
        reader.fail("ssd:System", "nested systems are not supported; expected components only")
    blocks = [reader.component(c) for c in comps if c.tag == _q("ssd:Component")]
    if not blocks:
        reader.fail("ssd:Elements", "expected at least one component")
    dt = reader.step_size(root, system, blocks)
    diagram = Diagram(dt, name=root.get("name") or system.get("name") or path.stem)
    for b in blocks:
        diagram.add(b)
    reader.connections(system, diagram)
    for b in blocks:
        diagram.trace_outputs(b.name)
    ex = root.find(_q("ssd:DefaultExperiment"))
    start = 0.0 if ex is None else reader.number(ex, "startTime", "DefaultExperiment", 0.0)
    stop = None if ex is None else reader.number(ex, "stopTime", "DefaultExperiment")
    return Archive(diagram, start, stop, folder)


# ----------------------------------------------------------------------------- peers
def _libcosim_execution(folder, dt):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy._internal import get_last_error_message

    log_output_level(CosimLogLevel.WARNING)
    kwargs = {} if dt is None else {"step_size": int(round(dt * 1e9))}
    execution = CosimExecution.from_ssp_file(str(folder), **kwargs)
    if execution is None or not execution._CosimExecution__ptr:
        raise UserError(f"libcosim could not load {folder}: {get_last_error_message()}")
    return execution


def run_libcosim(ssp_path, traces, dt, duration, observe=True, step_size_argument=False):
    """Run an exported SSP archive in libcosim (Jacobi, like our default).

    Parameters
    ----------
    ssp_path : str or path
        ``.ssp`` written by :func:`export_ssp`.
    traces : sequence of str
        ``"block.port"`` outputs to record.
    dt : float
        Communication step [s] of the archive (for the time grid of the results).
    duration : float
        [s].
    observe : bool
        Record the traces (False: only time the run).
    step_size_argument : bool
        Pass ``dt`` to ``from_ssp_file`` (default: libcosim reads the archive's OSP
        step-size annotation).

    Returns
    -------
    Results
        ``info["wall_s"]`` is the time of ``execution.step`` alone.
    """
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimObserver import CosimObserver

    times, n = communication_times(dt, duration)
    workdir = Path(tempfile.mkdtemp(prefix="tics-ssp-"))
    try:
        # libcosim reads SystemStructure.ssd from a folder
        with zipfile.ZipFile(ssp_path) as z:
            z.extractall(workdir)
        execution = _libcosim_execution(workdir, dt if step_size_argument else None)
        index = {s.name.decode(): s.index for s in execution.slave_infos()}
        refs = {}
        for name, i in index.items():
            refs[name] = {v.name.decode(): (v.reference, v.type)
                          for v in execution.slave_variables(i)}
        observer = None
        probes = []
        if observe:
            observer = CosimObserver.create_time_series(buffer_size=n + 2)
            execution.add_observer(observer)
            for ref in traces:
                b, p = ref.split(".", 1)
                if b not in index or p not in refs[b]:
                    raise UserError(f"libcosim: no variable {ref!r} in {ssp_path}")
                vr, vtype = refs[b][p]
                kind = CosimVariableType.INTEGER if vtype == CosimVariableType.INTEGER.value \
                    else CosimVariableType.REAL
                observer.start_time_series(index[b], value_reference=vr, variable_type=kind)
                probes.append((index[b], vr, kind))
        wall = time.perf_counter()
        ok = execution.step(step_count=n)
        wall = time.perf_counter() - wall
        # the observer holds the sample of t_k once step k+1 has begun: one more step
        # makes the sample at the end time available
        if observe and ok is not False:
            ok = execution.step(step_count=1)
        if ok is False:
            from libcosimpy._internal import get_last_error_message
            raise UserError(f"libcosim run of {ssp_path} failed: {get_last_error_message()}")
        signals = {}
        for ref, (i, vr, kind) in zip(traces if observe else (), probes):
            fetch = observer.time_series_integer_samples if kind == CosimVariableType.INTEGER \
                else observer.time_series_real_samples
            # one call returns at most a few thousand samples: read in chunks
            values = []
            while len(values) < n + 1:
                _, steps, v = fetch(i, vr, from_step=len(values),
                                    sample_count=min(1000, n + 1 - len(values)))
                if not len(v) or steps[0] != len(values):
                    break
                values += list(v)
            v = np.asarray(values, dtype=float)
            if v.size != n + 1:
                raise UserError(f"libcosim returned {v.size} samples of {ref}, expected {n + 1}")
            signals[ref] = v
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    return Results(times, signals, {}, {"master": "libcosim", "steps": n, "dt": dt,
                                        "wall_s": wall})


def ecos_available():
    """True when ecospy imports (it needs Debian's ``libtbb12``)."""
    try:
        import ecospy  # noqa: F401
    except (ImportError, OSError):
        return False
    return True


def run_ecos(ssp_path, traces, dt, duration, observe=True, parameter_set=True):
    """Run an SSP archive in ecos (ecospy), which follows the ``"jacobi-refresh"`` ordering.

    ecos applies only the parameter set named in ``init``. By default the archive's one set
    (:data:`PARAMETER_SET` in ours) is named, as a user of an archive from another tool
    would; ``parameter_set=None`` names none, as a user who does not know the name gets:
    our archives then run with the values their FMUs carry as defaults, the same ones
    (:func:`archive_fmus`). ecos advances time as ``t + dt`` in floating point (our masters
    use the nanosecond grid), so the traces agree to round-off, not bit for bit.

    Parameters
    ----------
    ssp_path : str or path
    traces : sequence of str
        ``"block.port"`` Real outputs to record (read after every step).
    dt, duration : float
        [s]
    observe : bool
        Record the traces (False: only time the run).
    parameter_set : True, str or None
        The set ``init`` applies: True for the archive's one set (none if it has none), a
        name, or None for no set.

    Returns
    -------
    Results
        ``info["wall_s"]`` is the stepping alone (``observe=False`` for timing);
        ``info["parameter_set"]`` the set applied (None: none).

    Raises
    ------
    UserError
        An archive ecos cannot load, or ``parameter_set=True`` with several sets.
    """
    from ecospy import EcosSimulation

    times, n = communication_times(dt, duration)
    if parameter_set is True:
        names = parameter_sets(ssp_path)
        if len(names) > 1:
            raise UserError(f"{ssp_path}: ecos applies one parameter set; found {names}, "
                            "expected one (or name the set: parameter_set)")
        parameter_set = names[0] if names else None
    ids = [ref.replace(".", "::", 1) for ref in traces] if observe else []
    trace = np.zeros((n + 1, len(ids)))
    try:
        sim = EcosSimulation(ssp_path=str(ssp_path), step_size=dt)
    except Exception as exc:  # noqa: BLE001 - ecospy raises a bare Exception
        raise UserError(f"ecos could not load {ssp_path}: {exc}") from None
    try:
        sim.init(0.0, parameter_set)
        trace[0] = [sim.get_real(i) for i in ids]
        wall = 0.0
        if observe:
            for k in range(n):
                sim.step()
                trace[k + 1] = [sim.get_real(i) for i in ids]
        else:
            wall = time.perf_counter()
            sim.step(n)
            wall = time.perf_counter() - wall
        sim.terminate()
    finally:
        sim.free()
    return Results(times, dict(zip(traces if observe else (), trace.T.copy())), {},
                   {"master": "ecos", "steps": n, "dt": dt, "wall_s": wall,
                    "parameter_set": parameter_set})


def parameter_sets(ssp_path):
    """Names of the parameter sets bound inline in an archive's components."""
    with zipfile.ZipFile(ssp_path) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    return sorted({p.get("name") for p in root.iter(_q("ssv:ParameterSet"))})
