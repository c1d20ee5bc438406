"""Build FMUs: generate the sources, compile them with gcc against fmpy's FMI headers, zip.

An FMU holds ``modelDescription.xml``, the binary for this platform
(``binaries/linux64/<model>.so`` for FMI 2.0, ``binaries/x86_64-linux/<model>.so`` for FMI
3.0) and ``sources/`` (plus ``sources/buildDescription.xml`` for FMI 3.0), so that
``fmpy compile`` rebuilds it on another platform.

Builds are incremental: the SHA-256 of everything that goes into the build (generated
sources, runtime, model description, compiler command) and the SHA-256 of the compiled
binary are stored as the archive comment. A cached FMU is reused only when that build hash
matches *and* its members are what the build wrote: the same member names, every text
member byte-identical to the freshly generated one, and the binary matching its recorded
hash. A damaged or edited member (a truncated ``.so`` that would crash the loader, a
duplicated value reference in the XML) therefore triggers a rebuild instead of being run.

:func:`fmu_with_start_values` gives an FMU of ours other parameter defaults by building it
again from its model with start-value overrides (compiled into the C tables and declared in
the XML alike), cached under ``fmus/start_values/`` of the build cache.
"""

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from toolbox.errors import UserError
from toolbox.fmi import ccode, xml
from toolbox.fmi.interface import available_models, load_interface, with_start_values
from toolbox.fmi.loader import read_model_description
from toolbox.io import atomic_path, remove_stale_temporaries
from toolbox.resources import cache_dir, package_path

#: compiler flags; -fvisibility=hidden exports only the FMI functions (their headers mark
#: them visible), -ffp-contract=off keeps the C arithmetic identical to CasADi's evaluation
CFLAGS = ("-shared", "-fPIC", "-O2", "-std=c99", "-fvisibility=hidden", "-ffp-contract=off",
          "-Wall", "-Wno-unused-function", "-Wno-unused-variable")

PLATFORM_DIR = {"2": "linux64", "3": "x86_64-linux"}


@dataclass(frozen=True)
class BuildResult:
    """Outcome of :func:`build_fmu`.

    Attributes
    ----------
    path : pathlib.Path
        The FMU file.
    rebuilt : bool
        False when the FMU was already up to date.
    seconds : float
        Wall time of the build [s].
    """

    path: Path
    rebuilt: bool
    seconds: float


def default_fmu_dir():
    """Where FMUs are built by default: ``fmus/`` in the build cache (``$TICS_CACHE_DIR``,
    see :func:`toolbox.resources.cache_dir`), read at each call."""
    return cache_dir("fmus")


def fmi_headers():
    """Folder of the FMI 2/3 C headers shipped with fmpy."""
    return package_path("fmpy", "c-code")


def fmu_filename(model, fmi):
    """File name of a model's FMU: ``<model>.fmu`` (FMI 2.0), ``<model>-fmi3.fmu`` (3.0)."""
    return f"{model}.fmu" if fmi == "2" else f"{model}-fmi3.fmu"


def _check_fmi(fmi):
    fmi = str(fmi)
    if fmi not in ("2", "3"):
        raise UserError(f"expected 2 or 3, found {fmi!r}", parameter="fmi")
    return fmi


#: generated sources by (model, FMI version, start values): the package's model specs and
#: runtime do not change while a process runs, and the up-to-date check of every
#: build_fmu call (every diagram a study builds) needs them
_SOURCES = {}


def generate_sources(model, fmi="2", start_values=None):
    """Everything that goes into the FMU except the binary.

    ``start_values`` (parameter name -> value) replaces the defaults of those parameters
    (see :func:`toolbox.fmi.interface.with_start_values`). Generated once per process for
    each model, version and set of start values.

    Returns
    -------
    dict
        Archive path -> text: ``modelDescription.xml`` and ``sources/*`` (a new dict).
    """
    fmi = _check_fmi(fmi)
    key = (model, fmi, tuple(sorted(start_values.items())) if start_values else None)
    if key not in _SOURCES:
        _SOURCES[key] = _generate_sources(model, fmi, start_values)
    return dict(_SOURCES[key])


def _generate_sources(model, fmi, start_values):
    iface = load_interface(model)
    if start_values:
        iface = with_start_values(iface, start_values)
    equations = ccode.generate_equations(iface)
    # the token is a digest of the interface and equations, so an unchanged model keeps
    # its GUID and a binary never meets a description it was not built for
    placeholder = "{00000000-0000-0000-0000-000000000000}"
    digest = hashlib.sha256()
    digest.update(xml.model_description(iface, fmi, placeholder).encode())
    for text in equations.values():
        digest.update(text.encode())
    token = "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=4)) + "}"
    files = {"modelDescription.xml": xml.model_description(iface, fmi, token)}
    sources = dict(equations)
    sources["model.c"] = ccode.generate_model(iface, token)
    sources.update(ccode.runtime_sources(fmi))
    if fmi == "3":
        sources["buildDescription.xml"] = xml.build_description(iface)
    files.update({f"sources/{k}": v for k, v in sorted(sources.items())})
    return files


def _compiler():
    cc = os.environ.get("CC", "gcc")
    path = shutil.which(cc)
    if path is None:
        raise UserError(f"C compiler {cc!r} not found on PATH; install gcc (or set CC) to "
                        "build FMUs")
    return path


def _build_hash(files, command):
    digest = hashlib.sha256()
    for name, text in sorted(files.items()):
        digest.update(name.encode() + b"\0" + text.encode() + b"\0")
    digest.update(" ".join(command).encode())
    return digest.hexdigest()


def _comment(digest, binary):
    return f"{digest} {hashlib.sha256(binary).hexdigest()}"


#: archives that passed :func:`cached_fmu_ok` in this process, by path, inode, size,
#: modification time and build hash: a file that is written again is checked again
_CHECKED = set()


def cached_fmu_ok(path, files, digest, model, fmi):
    """Whether the FMU at ``path`` is exactly what building ``files`` wrote.

    Checks the build hash in the archive comment, the member names, every generated member
    byte for byte and the binary against the hash recorded next to the build hash. Reading
    each member also checks its CRC-32. Any damage, or an archive from another build, gives
    False (the caller rebuilds).
    """
    binary_name = f"binaries/{PLATFORM_DIR[fmi]}/{model}.so"
    try:
        st = Path(path).stat()
        seen = (str(Path(path).resolve()), st.st_ino, st.st_size, st.st_mtime_ns, digest)
        if seen in _CHECKED:          # this very file, unchanged since it passed
            return True
        with zipfile.ZipFile(path) as z:
            stored, _, binary_hash = z.comment.decode("ascii", "replace").partition(" ")
            if stored != digest or len(binary_hash) != 64:
                return False
            if sorted(z.namelist()) != sorted([*files, binary_name]):
                return False
            for name, text in files.items():
                if z.read(name) != text.encode():
                    return False
            ok = hashlib.sha256(z.read(binary_name)).hexdigest() == binary_hash
        if ok:
            _CHECKED.add(seen)
        return ok
    except Exception:   # noqa: BLE001 - zipfile, zlib and OS errors all mean "damaged"
        return False


def _compile(model, fmi, files, cc, workdir):
    src = Path(workdir) / "sources"
    src.mkdir()
    for name, text in files.items():
        if name.startswith("sources/"):
            (src / name[len("sources/"):]).write_text(text)
    lib = Path(workdir) / f"{model}.so"
    run_compiler([cc, *CFLAGS, f"-I{fmi_headers()}", f"-I{src}",
                  *[str(src / f) for f in ccode.compiled_sources(fmi)], "-o", str(lib), "-lm"],
                 f"building {model} (FMI {fmi})")
    return lib.read_bytes()


def run_compiler(command, what):
    """Run a compiler command line; a UserError naming ``what`` and carrying the
    compiler's message when it cannot run or fails."""
    try:
        proc = subprocess.run(command, capture_output=True, text=True, check=False)
    except OSError as exc:
        raise UserError(f"cannot run the C compiler {command[0]}: {exc}") from None
    if proc.returncode != 0:
        message = " | ".join(line for line in proc.stderr.splitlines() if line.strip())[:2000]
        raise UserError(f"{what} failed: {Path(command[0]).name} exited with status "
                        f"{proc.returncode}: {message}")


def _write_zip(path, files, binary, model, fmi, comment):
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            # fixed timestamps make identical inputs give identical archives
            def add(name, data):
                info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                z.writestr(info, data)

            add("modelDescription.xml", files["modelDescription.xml"])
            add(f"binaries/{PLATFORM_DIR[fmi]}/{model}.so", binary)
            for name, text in files.items():
                if name != "modelDescription.xml":
                    add(name, text)
            z.comment = comment.encode("ascii")


def build_fmu(model, fmi="2", out=None, force=False, start_values=None, filename=None):
    """Build one FMU, unless it is up to date.

    Parameters
    ----------
    model : str
        Model name (a folder of ``fmus/``).
    fmi : {"2", "3"}
        FMI version.
    out : str or path, optional
        Output folder (default :func:`default_fmu_dir`, the build cache's ``fmus/``). A
        model's FMU for another folder is built in the cache (when not there yet) and
        copied: the same bytes, one compilation for every folder.
    force : bool
        Rebuild even when up to date.
    start_values : dict, optional
        Parameter name -> default value baked into this FMU (C tables and XML alike).
    filename : str, optional
        File name in ``out`` (default :func:`fmu_filename`).

    Returns
    -------
    BuildResult

    Raises
    ------
    UserError
        Unknown model, no C compiler, or a failed compilation (with the compiler's message).
    """
    t0 = time.perf_counter()
    fmi = _check_fmi(fmi)
    cc = _compiler()
    files = generate_sources(model, fmi, start_values)
    command = [cc, *CFLAGS]
    digest = _build_hash(files, command)
    out = Path(out) if out is not None else default_fmu_dir()
    path = out / (filename or fmu_filename(model, fmi))
    if not force and path.is_file() and cached_fmu_ok(path, files, digest, model, fmi):
        return BuildResult(path, False, time.perf_counter() - t0)
    if not force and start_values is None and filename is None and \
            _copied_from_cache(model, fmi, files, digest, path):
        return BuildResult(path, True, time.perf_counter() - t0)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path.parent)   # left by builds that were killed
    with tempfile.TemporaryDirectory(prefix=f".{model}.{os.getpid()}.", suffix=".partial",
                                     dir=path.parent) as work:
        binary = _compile(model, fmi, files, cc, work)
    _write_zip(path, files, binary, model, fmi, _comment(digest, binary))
    return BuildResult(path, True, time.perf_counter() - t0)


def _copied_from_cache(model, fmi, files, digest, path):
    """Put the build cache's FMU of ``model`` at ``path`` (another folder), building it in
    the cache first when it is missing there: one compilation serves every folder a model
    is built into. False when ``path`` is the cache's own file or the cache cannot be
    written (the caller then compiles into ``path``)."""
    cached = default_fmu_dir() / fmu_filename(model, fmi)
    if cached.resolve() == path.resolve():
        return False
    try:
        if not (cached.is_file() and cached_fmu_ok(cached, files, digest, model, fmi)):
            build_fmu(model, fmi)
        with atomic_path(path) as tmp:
            shutil.copyfile(cached, tmp)   # the bytes just checked (or built) in the cache
    except OSError:
        return False
    return True


def tics_build_of(path):
    """What :func:`build_fmu` built ``path`` from, if it did.

    Returns
    -------
    tuple or None
        ``(model, fmi, start_values)``: the model, the FMI version ("2" or "3") and the
        parameters whose defaults the build overrides (name -> value). None for an FMU that is
        not a build of the current model: another exporter's, an unreadable one, or one built
        from an older version of the model (its modelDescription.xml is not the one a build
        writes today).
    """
    try:
        md = read_model_description(path, validate=False)
    except UserError:
        return None
    if not (md.generationTool or "").startswith("tics") or md.coSimulation is None:
        return None
    model = md.coSimulation.modelIdentifier
    if model not in available_models():
        return None
    fmi = "3" if md.fmiVersion.startswith("3") else "2"
    defaults = {p.name: p for p in load_interface(model).parameters}
    starts = {}
    try:
        for v in md.modelVariables:
            p = defaults.get(v.name) if v.causality == "parameter" else None
            if p is not None:
                x = int(v.start) if p.type == "Integer" else float(v.start)
                if x != p.start:
                    starts[v.name] = x
        files = generate_sources(model, fmi, starts)
        with zipfile.ZipFile(path) as z:
            current = z.read("modelDescription.xml") == files["modelDescription.xml"].encode()
    except (UserError, TypeError, ValueError, KeyError, OSError, zipfile.BadZipFile):
        return None
    return (model, fmi, starts) if current else None


def fmu_with_start_values(path, values, out=None):
    """The FMU ``path`` (a build of ours) with ``values`` as its parameters' defaults.

    The FMU is built again from its model (:func:`build_fmu` with ``start_values``), so its
    modelDescription.xml start values and the defaults its binary uses when an importer sets
    nothing agree. The defaults ``path`` already overrides are kept unless ``values`` names
    them. Builds are cached (one file per set of overrides), and none is made when the
    result would be ``path`` itself or the model's plain build.

    Parameters
    ----------
    path : str or path
        An FMU written by :func:`build_fmu`.
    values : dict
        Parameter name -> value.
    out : str or path, optional
        Cache folder of the builds with overrides (default ``start_values/`` in
        :func:`default_fmu_dir`).

    Returns
    -------
    tuple or None
        ``(result, start_values)``: the :class:`BuildResult` and the overrides it carries
        (empty for the plain build). None when ``path`` is not a build of the current model
        (:func:`tics_build_of`): its defaults cannot be changed without editing its binary.

    Raises
    ------
    UserError
        A value outside its parameter's range, or a failed compilation.
    """
    found = tics_build_of(path)
    if found is None:
        return None
    model, fmi, starts = found
    defaults = {p.name: p.start for p in load_interface(model).parameters}
    wanted = {**starts, **values}
    overrides = {k: v for k, v in wanted.items() if k not in defaults or v != defaults[k]}
    if overrides == starts:
        return BuildResult(Path(path), False, 0.0), starts
    if not overrides:
        return build_fmu(model, fmi), {}
    # one file per set of overrides: exports of different designs do not rebuild each other's
    key = json.dumps(sorted((k, float(v)) for k, v in overrides.items()))
    filename = (f"{Path(fmu_filename(model, fmi)).stem}-"
                f"{hashlib.sha256(key.encode()).hexdigest()[:12]}.fmu")
    out = Path(out) if out is not None else default_fmu_dir() / "start_values"
    return build_fmu(model, fmi, out, start_values=overrides, filename=filename), overrides


def _progress(i, n, result, model, fmi):
    state = f"built in {result.seconds:.1f} s" if result.rebuilt else "up to date"
    print(f"[{i}/{n}] {model} (FMI {fmi}): {state} -> {result.path}", file=sys.stderr,
          flush=True)


def build_fmus(models, fmi="2", out=None, workers=2):
    """Build several FMUs, two compilations at a time, printing one line per FMU.

    Returns
    -------
    list of BuildResult
    """
    models = list(models) or available_models()
    for m in models:
        load_interface(m)  # fail on an unknown model before compiling anything
    results = []
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(build_fmu, m, fmi, out) for m in models]
        for i, (m, fut) in enumerate(zip(models, futures), start=1):
            result = fut.result()
            _progress(i, len(models), result, m, fmi)
            results.append(result)
    return results
