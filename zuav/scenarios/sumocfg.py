"""What a SUMO scenario is made of: a ``.sumocfg`` file read, and its demand files scanned.

A SUMO configuration (``sumo -c FILE.sumocfg``) is XML: a root ``<configuration>`` (SUMO
itself writes ``<sumoConfiguration>``) holding sections (``<input>``, ``<time>``,
``<processing>``, ...) of options ``<name value="..."/>`` (as SUMO reads it: ``v="..."``
or the element's text also give a value, options may stand at any depth, and SUMO's
short names and synonyms, ``n`` or ``net`` for ``net-file``, count). `read_sumocfg` reads
it without SUMO and returns:

- the input files (``net-file``, ``route-files``, ``additional-files``), resolved against
  the file's folder as SUMO does, each checked to exist;
- its ``begin``, ``end`` and ``step-length`` (seconds; SUMO's ``h:m:s`` form is accepted);
- every other option, as ``--name value`` for SUMO's command line, minus what would write
  files or wait for a client (the ``<output>`` and ``<gui_only>`` sections, ``*-output``,
  logs, ``save-*``, ``remote-port``) and minus what zuav sets itself (begin, end, step
  length, seeds, the input files). Values naming files that exist beside the
  configuration are made absolute.

`quiet_additional` makes a copy of an additional file without what would write files
(edgeData, laneData, detectors, route and vType probes, timed events; ``output``
attributes, such as a calibrator's), so a run writes only its run directory.

`scan_demand` streams routes and additional files once: whether they bring vehicles
(``<vehicle>``, ``<trip>``, ``<flow>``, at any depth, so emitters and calibrators in
additional files count), the first and last departure, and the ids of their named routes.

Nothing here imports SUMO. Every problem is an `InputError` of one line naming the file.
"""

from __future__ import annotations

import contextlib
import gzip
import math
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from zuav.errors import InputError

VEHICLE_TAGS = frozenset({"vehicle", "trip", "flow"})
ROUTE_TAGS = frozenset({"route", "routeDistribution"})
INPUT_KEYS = {"net-file": "net-file", "n": "net-file", "net": "net-file",
              "route-files": "route-files", "r": "route-files", "routes": "route-files",
              "additional-files": "additional-files", "a": "additional-files",
              "additional": "additional-files"}
"""The input options by every name SUMO takes for them: long, short and synonym."""
TIME_KEYS = {"begin": "begin", "b": "begin", "end": "end", "e": "end",
             "step-length": "step-length"}
SET_BY_ZUAV = frozenset({
    "seed", "random", "no-step-log", "no-warnings", "duration-log.disable",
    "configuration-file",
    "save-configuration", "remote-port", "num-clients", "gui", "start", "quit-on-end",
    "verbose", "duration-log.statistics", "print-options", "help", "version",
    "xml-validation", "xml-validation.net", "xml-validation.routes",
})
DROPPED_SECTIONS = frozenset({"output", "gui_only"})


@dataclass(frozen=True)
class SumoConfig:
    """A .sumocfg file, read (see the module docstring)."""

    path: Path
    net: Path
    routes: tuple[Path, ...] = ()
    additional: tuple[Path, ...] = ()
    begin: float | None = None
    end: float | None = None
    step_length: float | None = None
    options: dict[str, str] = field(default_factory=dict)
    """Other options, name (long form, no dashes) -> value, as the file gave them."""

    def command_line(self, without: Iterable[str] = ()) -> list[str]:
        """The options as SUMO command-line arguments, minus those named in `without`
        (which zuav sets itself for this start; SUMO refuses an option given twice)."""
        skip = set(without)
        out: list[str] = []
        for k, v in self.options.items():
            if k not in skip:
                out += [f"-{k}" if len(k) == 1 else f"--{k}", v]  # SUMO's short forms
        return out


def readable(path: Path, what: str) -> None:
    if not path.exists():
        raise InputError(f"{what} {path} does not exist")
    if not path.is_file():
        raise InputError(f"{what} {path} is not a file")
    try:
        with open(path, "rb") as f:
            f.read(1)
    except OSError as e:
        raise InputError(f"{what} {path} cannot be read: {e.strerror or e}") from None


@contextlib.contextmanager
def xml_events(path: Path, what: str, events: tuple[str, ...]) -> Iterator[Iterator[Any]]:
    """Stream (event, element) pairs of a plain or gzipped XML file; InputError if bad."""
    readable(path, what)
    with open(path, "rb") as raw:
        gz = raw.read(2) == b"\x1f\x8b"
    opener = gzip.open if gz else open
    try:
        with opener(path, "rb") as f:
            yield ET.iterparse(f, events=events)
    except ET.ParseError as e:
        raise InputError(f"{what} {path} is not XML ({e})") from None
    except (OSError, EOFError, UnicodeDecodeError) as e:
        raise InputError(f"{what} {path} cannot be read: {e}") from None


def parse_time(text: str) -> float | None:
    """SUMO's time value: seconds, or [[d:]h:]m:s; None when not a number."""
    try:
        parts = [float(p) for p in text.strip().split(":")]
    except ValueError:
        return None
    if not parts or len(parts) > 4:
        return None
    seconds = 0.0
    for unit, value in zip((1.0, 60.0, 3600.0, 86400.0), reversed(parts), strict=False):
        seconds += unit * value
    return seconds if math.isfinite(seconds) else None


def _drops(name: str) -> bool:
    return (name in SET_BY_ZUAV or name.endswith("-output") or "-output." in name
            or name.startswith("save-") or name in ("log", "message-log", "error-log",
                                                   "output-prefix", "log-file"))


def read_sumocfg(path: str | Path) -> SumoConfig:
    """Read a SUMO configuration file; InputError (one line naming it) if unusable."""
    p = Path(path).expanduser()
    what = "SUMO config"
    raw: list[tuple[str, str, str]] = []  # (section, name, value)
    with xml_events(p, what, ("start",)) as events:
        root = None
        for _, elem in events:
            if root is None:
                root = elem
                if _local(elem.tag) not in ("configuration", "sumoConfiguration"):
                    raise InputError(f"{what} {p} is not a SUMO configuration: its root "
                                     f"element is <{elem.tag}>, expected <configuration>")
                break
    # The file is small: parse it whole. As SUMO reads one, every element below the root,
    # at any depth, is an option if it has a value: its `value` or `v` attribute, or its
    # text; the sections (<input>, <time>, ...) only group them.
    tree = ET.parse(p) if not _gzipped(p) else ET.ElementTree(ET.fromstring(
        gzip.decompress(p.read_bytes())))
    root = tree.getroot()
    parents = {child: elem for elem in root.iter() for child in elem}
    for opt in root.iter():
        value = opt.get("value", opt.get("v"))
        if value is None and len(opt) == 0 and (opt.text or "").strip():
            value = (opt.text or "").strip()
        if opt is not root and value is not None:
            parent = parents[opt]
            raw.append(("" if parent is root else _local(parent.tag), _local(opt.tag), value))
    base = p.resolve().parent
    files: dict[str, tuple[Path, ...]] = {}
    times: dict[str, float] = {}
    options: dict[str, str] = {}
    for section, name, value in raw:
        if name in INPUT_KEYS:
            key = INPUT_KEYS[name]
            items = [x.strip() for x in value.split(",") if x.strip()]
            paths = []
            for item in items:
                f = Path(item).expanduser()
                f = f if f.is_absolute() else base / f
                if not f.is_file():
                    raise InputError(f"{what} {p} names a {key} that does not exist: {item}")
                paths.append(f)
            files[key] = tuple(paths)
        elif name in TIME_KEYS:
            t = parse_time(value)
            if t is None:
                raise InputError(f"{what} {p} has a malformed {TIME_KEYS[name]} {value!r}")
            times[TIME_KEYS[name]] = t
        elif section in DROPPED_SECTIONS or _drops(name):
            continue
        else:
            options[name] = _absolute(value, base)
    if not files.get("net-file"):
        raise InputError(f"{what} {p} names no net-file")
    step = times.get("step-length")
    if step is not None and not step > 0:
        raise InputError(f"{what} {p} has a step-length of {step:g} s, expected > 0")
    return SumoConfig(path=p.resolve(), net=files["net-file"][0],
                      routes=files.get("route-files", ()),
                      additional=files.get("additional-files", ()),
                      begin=times.get("begin"), end=times.get("end"), step_length=step,
                      options=options)


def _local(tag: str) -> str:
    """An element's name without its XML namespace (``{uri}name``), as SUMO reads it."""
    return tag.rsplit("}", 1)[-1]


def _gzipped(p: Path) -> bool:
    with open(p, "rb") as f:
        return f.read(2) == b"\x1f\x8b"


def _absolute(value: str, base: Path) -> str:
    """A value whose comma-separated items all name files beside the config, made
    absolute (SUMO resolves them against the config's folder; zuav passes them on the
    command line, where they would be resolved against the working directory)."""
    items = [x.strip() for x in value.split(",")]
    if not value.strip() or not all(items):
        return value
    try:
        if all(not Path(x).is_absolute() and (base / x).is_file() for x in items):
            return ",".join(str(base / x) for x in items)
    except OSError:
        pass
    return value


@dataclass(frozen=True)
class DemandScan:
    """What routes / additional files bring (see `scan_demand`)."""

    vehicles: bool = False
    first: float | None = None
    """Earliest numeric departure (vehicle, trip) or flow begin."""
    last: float | None = None
    """Latest numeric departure or flow end."""
    route_ids: tuple[str, ...] = ()
    """Named routes (and route distributions) at the top level of the files."""


def scan_demand(routes: Iterable[Path], additional: Iterable[Path] = (),
                full: bool = True) -> DemandScan:
    """Stream the files once (see the module docstring). Route files must have a
    <routes> (or <additional>) root; additional files may have any root.

    With `full` false the scan stops at the first vehicle (its `first` and `last` are
    then partial): enough when a config gives both begin and end, so that a large routes
    file is not read to its end. The result is remembered per (file, size, modification
    time), so a file is read once however many times a run asks (settings, probe,
    source)."""
    routes, additional = [Path(r) for r in routes], [Path(a) for a in additional]
    key = []
    for p in routes + additional:
        try:
            st = p.stat()
            key.append((str(p.resolve()), st.st_size, st.st_mtime_ns))
        except OSError:
            return _scan(routes, additional, full)  # the scan reports the problem
    k = (tuple(key), len(routes), full)
    if k not in _SCANS:
        _SCANS[k] = _scan(routes, additional, full)
    return _SCANS[k]


_SCANS: dict[tuple, DemandScan] = {}


def _scan(routes: list[Path], additional: list[Path], full: bool = True) -> DemandScan:
    first = last = None
    vehicles = False
    ids: list[str] = []
    files = [(Path(r), "SUMO routes file", True) for r in routes] + [
        (Path(a), "SUMO additional file", False) for a in additional]
    for path, what, strict in files:
        with xml_events(path, what, ("start", "end")) as events:
            depth = 0
            root = None
            for event, elem in events:
                if event == "end":
                    depth -= 1
                    if depth == 1:
                        root.clear()
                    continue
                depth += 1
                if root is None:
                    root = elem
                    if strict and elem.tag not in ("routes", "additional"):
                        raise InputError(f"{what} {path} is not a routes file: its root "
                                         f"element is <{elem.tag}>, expected <routes>")
                    continue
                if depth == 2 and elem.tag in ROUTE_TAGS and elem.get("id"):
                    ids.append(elem.get("id", ""))
                if elem.tag in VEHICLE_TAGS:
                    vehicles = True
                    starts = [parse_time(elem.get("depart", elem.get("begin", "0")))]
                    ends = starts + ([parse_time(elem.get("end", ""))]
                                     if elem.tag == "flow" else [])
                    for t in starts:
                        if t is not None:
                            first = t if first is None else min(first, t)
                    for t in ends:
                        if t is not None:
                            last = t if last is None else max(last, t)
                    if not full:
                        break
    if vehicles and first is None:
        first = 0.0  # only "triggered" departures and the like
    return DemandScan(vehicles=vehicles, first=first, last=last if vehicles else None,
                      route_ids=tuple(dict.fromkeys(ids)))


OUTPUT_TAGS = frozenset({
    "edgeData", "laneData", "edgeRelations", "tazRelations", "e1Detector", "inductionLoop",
    "e2Detector", "laneAreaDetector", "e3Detector", "entryExitDetector",
    "instantInductionLoop", "routeProbe", "vTypeProbe", "timedEvent",
})
"""Elements of additional files that (only) write output files."""
REFERENCES = ("file", "href")
"""Attributes of the other elements that name input files (a rerouter's definitions, a
variable speed sign's, an include), resolved against the file they are in."""


def quiet_additional(path: Path, folder: Path) -> Path:
    """`path` itself when it writes no output, else a copy in `folder` without the
    elements that write files (`OUTPUT_TAGS`) and without ``output`` attributes (a
    calibrator's), with the input files it names made absolute."""
    with xml_events(path, "SUMO additional file", ("start",)) as events:
        writes = any(elem.tag in OUTPUT_TAGS or "output" in elem.attrib
                     for _, elem in events)
    if not writes:
        return path
    tree = ET.parse(path) if not _gzipped(path) else ET.ElementTree(
        ET.fromstring(gzip.decompress(path.read_bytes())))
    base = path.resolve().parent
    for parent in list(tree.iter()):
        for child in list(parent):
            if child.tag in OUTPUT_TAGS:
                parent.remove(child)
                continue
            child.attrib.pop("output", None)
            for key in REFERENCES:
                ref = child.get(key)
                if ref and not Path(ref).is_absolute():
                    child.set(key, str(base / ref))
    out = folder / f"quiet-{len(list(folder.glob('quiet-*')))}-{path.name.removesuffix('.gz')}"
    tree.write(out, encoding="UTF-8", xml_declaration=True)
    return out
