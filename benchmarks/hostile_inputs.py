"""A campaign of hostile inputs against pfnav's promise for bad input.

The promise: bad input ends with one line on stderr naming the file (and the line where
there is one) and exit status 2, never a traceback; a run that goes on (exit 0) writes
finite output and counts every sample it skipped.

Each case is a command line built on small logs — pfnav's simulated along-track CSVs, a
simulated 3-D drive, the first 150 s of drive0708 (csv-timetag IMU, RTKLIB .pos, an NMEA
copy of its fixes) and walk0827 (its UBX log) — with one thing broken, and what the
promise says must happen: an error naming a file, or a run with at least k samples
counted as skipped. Every case runs as its own ``python -m pfnav.cli`` process (memory
limited to 6 GiB, 180 s), and is classed by what it did:

- ``ok error`` — exit 2, one line, naming the file expected; ``ok run`` — exit 0, finite
  outputs, valid JSON, the skipped samples counted;
- ``traceback`` — a traceback, another exit status, a kill or a hang;
- ``garbage`` — exit 0 with NaN/inf in the solution, invalid JSON, or null scores;
- ``silent loss`` — exit 0, but fewer samples counted as skipped than were broken;
- ``misleading`` — exit 2, but several lines, or a line that does not name the file;
- ``accepted`` — exit 0 where the input should have been refused;
- ``refused`` — exit 2 on an input pfnav should have run.

Usage::

    python benchmarks/hostile_inputs.py [--work DIR] [--jobs 2] [--only CLASS] \
        [--save results.csv] [--before old.csv]

prints the table (class → outcome counts; with ``--before``, before → after per case).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import random
import re
import shutil
import subprocess
import sys
import time
from collections import Counter, defaultdict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("PFNAV_DATA", ROOT.parent / "shared" / "data"))
# the example configs (PFNAV_EXAMPLES: those of another checkout, to rerun the campaign
# on an older version)
EXAMPLES = Path(os.environ.get("PFNAV_EXAMPLES", ROOT / "examples"))
PY = sys.executable


@dataclass
class Case:
    klass: str
    name: str
    args: list[str]
    expect: str  # "error" or "run"
    names: str | None = None  # what the error line must name
    skipped: int = 0  # the samples a run must count as skipped (at least)
    out: Path | None = None  # the output folder of a run
    files: dict = field(default_factory=dict)


# ---------------------------------------------------------------- the base logs


def sh(*args: str) -> None:
    subprocess.run([PY, "-m", "pfnav.cli", *args], check=True, capture_output=True)


def nmea_sentence(body: str) -> str:
    c = 0
    for ch in body:
        c ^= ord(ch)
    return f"${body}*{c:02X}"


def pos_to_nmea(pos: Path, out: Path) -> None:
    """GGA and RMC sentences for each epoch of an RTKLIB .pos (UTC = GPST − 18 s)."""
    import datetime as dt

    lines = []
    for ln in pos.read_text().splitlines():
        if ln.startswith("%") or not ln.strip():
            continue
        tok = ln.split()
        when = dt.datetime.strptime(tok[0] + " " + tok[1], "%Y/%m/%d %H:%M:%S.%f")
        when -= dt.timedelta(seconds=18)
        lat, lon, h = float(tok[2]), float(tok[3]), float(tok[4])
        vn, ve = (float(tok[15]), float(tok[16])) if len(tok) > 16 else (0.0, 0.0)
        hms = when.strftime("%H%M%S.") + f"{when.microsecond // 10000:02d}"
        la = f"{int(abs(lat)):02d}{(abs(lat) % 1) * 60:09.6f},{'N' if lat >= 0 else 'S'}"
        lo = f"{int(abs(lon)):03d}{(abs(lon) % 1) * 60:09.6f},{'E' if lon >= 0 else 'W'}"
        lines.append(nmea_sentence(f"GPGGA,{hms},{la},{lo},4,12,0.8,{h:.3f},M,0.0,M,,"))
        spd = math.hypot(vn, ve) / 0.514444
        crs = math.degrees(math.atan2(ve, vn)) % 360.0
        lines.append(
            nmea_sentence(f"GPRMC,{hms},A,{la},{lo},{spd:.3f},{crs:.2f},{when:%d%m%y},,,A")
        )
    out.write_text("\n".join(lines) + "\n")


def cut_pos(src: Path, dst: Path, seconds: float) -> None:
    out, t0 = [], None
    import datetime as dt

    for ln in src.read_text().splitlines():
        if ln.startswith("%") or not ln.strip():
            out.append(ln)
            continue
        tok = ln.split()
        when = dt.datetime.strptime(tok[0] + " " + tok[1], "%Y/%m/%d %H:%M:%S.%f")
        t0 = t0 or when
        if (when - t0).total_seconds() <= seconds:
            out.append(ln)
    dst.write_text("\n".join(out) + "\n")


def build_bases(work: Path) -> dict[str, dict[str, Path]]:
    b = work / "base"
    if (b / "done").exists():
        return _bases(b)
    shutil.rmtree(b, ignore_errors=True)
    b.mkdir(parents=True)
    sh("simulate", "--out", str(b / "sim1d"), "--duration", "60")
    sh("simulate", "--model", "strapdown", "--out", str(b / "sim3d"), "--duration", "150")
    d = b / "drive"
    d.mkdir()
    src = DATA / "drive0708"
    imu_lines = (src / "imu_1934.csv").read_text().splitlines(keepends=True)
    (d / "imu.csv").write_text("".join(imu_lines[:18000]))
    shutil.copy(src / "imu_1934.csv.tag", d / "imu.csv.tag")
    cut_pos(src / "gnss_1934_sf.pos", d / "gnss.pos", 150.0)
    pos_to_nmea(d / "gnss.pos", d / "gnss.nmea")
    w = b / "walk"
    w.mkdir()
    for name in ("imu_1730.csv", "imu_1730.csv.tag", "gnss_1730.ubx", "gnss_1730_sf.pos"):
        shutil.copy(DATA / "walk0827" / name, w / name)
    (b / "done").write_text("")
    return _bases(b)


def _bases(b: Path) -> dict[str, dict[str, Path]]:
    return {
        "sim1d": {k: b / "sim1d" / f"{k}.csv" for k in ("imu", "gnss", "truth")},
        "sim3d": {"imu": b / "sim3d/imu.csv", "gnss": b / "sim3d/gnss.pos",
                  "truth": b / "sim3d/truth.pos"},
        "drive": {"imu": b / "drive/imu.csv", "gnss": b / "drive/gnss.pos",
                  "truth": b / "drive/gnss.pos", "nmea": b / "drive/gnss.nmea",
                  "config": EXAMPLES / "drive0708.toml"},
        "walk": {"imu": b / "walk/imu_1730.csv", "gnss": b / "walk/gnss_1730_sf.pos",
                 "ubx": b / "walk/gnss_1730.ubx", "truth": b / "walk/gnss_1730_sf.pos",
                 "config": EXAMPLES / "walk0827.toml"},
    }  # fmt: skip


# ---------------------------------------------------------------- the cases


class Builder:
    def __init__(self, work: Path, bases: dict):
        self.work, self.bases, self.cases, self.n = work / "cases", bases, [], 0
        shutil.rmtree(self.work, ignore_errors=True)
        self.work.mkdir(parents=True)

    def dir(self) -> Path:
        self.n += 1
        d = self.work / f"c{self.n:03d}"
        d.mkdir()
        return d

    def run_args(self, base: str, model: str, files: dict, out: Path, extra=()) -> list[str]:
        f = {**self.bases[base], **files}
        args = ["run", "--model", model, "--imu", str(f["imu"]), "--gnss", str(f["gnss"])]
        if f.get("truth") is not None:
            args += ["--truth", str(f["truth"])]
        if "config" in f and f["config"] is not None:
            args += ["--config", str(f["config"])]
        args += ["--out", str(out), "--no-figures"]
        if model == "strapdown" and "--filter" not in extra:
            args += ["--filter", "ekf"]
        if model == "along-track" and "--filter" not in extra:
            args += ["--filter", "ekf"]  # the cheapest: the campaign tests the input path
        return args + list(extra)

    def add(self, klass, name, base, model, files=None, expect="run", names=None,
            skipped=0, extra=()) -> Case:  # fmt: skip
        d = self.dir()
        files = {k: (v(d) if callable(v) else v) for k, v in (files or {}).items()}
        out = d / "out"
        if isinstance(names, str) and names.startswith("@"):
            names = files[names[1:]]  # the file the case made for that slot
        elif callable(names):
            names = names(d)
        c = Case(klass, name, self.run_args(base, model, files, out, extra), expect,
                 None if names is None else str(names), skipped, out, files)  # fmt: skip
        self.cases.append(c)
        return c

    def add_cmd(self, klass, name, args_fn, expect="error", names=None, out=None) -> Case:
        d = self.dir()
        args = args_fn(d)
        n = names(d) if callable(names) else names
        c = Case(klass, name, args, expect, None if n is None else str(n), 0,
                 out(d) if callable(out) else out)  # fmt: skip
        self.cases.append(c)
        return c


def text_mutant(src: Path, fn, name: str | None = None, binary=False):
    """A factory: the case's copy of ``src`` changed by ``fn`` (lines → lines, or bytes)."""

    def make(d: Path) -> Path:
        dst = d / (name or src.name)
        if binary:
            dst.write_bytes(fn(src.read_bytes()))
        else:
            lines = src.read_text().splitlines()
            dst.write_text("\n".join(fn(lines)) + "\n")
        tag = src.with_name(src.name + ".tag")
        if tag.exists():
            shutil.copy(tag, d / (dst.name + ".tag"))
        return dst

    return make


def raw_mutant(src: Path, data_fn, name: str | None = None):
    def make(d: Path) -> Path:
        dst = d / (name or src.name)
        dst.write_bytes(data_fn(src.read_bytes()))
        tag = src.with_name(src.name + ".tag")
        if tag.exists():
            shutil.copy(tag, d / (dst.name + ".tag"))
        return dst

    return make


def path_kind(kind: str, src: Path):
    def make(d: Path) -> Path:
        p = d / src.name
        if kind == "missing":
            return d / ("no_" + src.name)
        if kind == "directory":
            p.mkdir()
        elif kind == "symlink-loop":
            os.symlink(d / "loop_b", d / "loop_a")
            os.symlink(d / "loop_a", d / "loop_b")
            return d / "loop_a"
        elif kind == "empty":
            p.write_text("")
        return p

    return make


def csv_mutations(header_rows: int = 1) -> dict:
    """Line mutations of a CSV with a header: name → (fn, expect, skipped)."""
    h = header_rows

    def at(lines, k, fn):
        lines = list(lines)
        lines[k] = fn(lines[k])
        return lines

    def first_field(fn):
        return lambda ln: ",".join([fn(ln.split(",")[0])] + ln.split(",")[1:])

    def last_field(fn):
        return lambda ln: ",".join(ln.split(",")[:-1] + [fn(ln.split(",")[-1])])

    mid = 40
    return {
        "utf8-bom": (lambda L: ["\ufeff" + L[0]] + L[1:], "run", 0),
        "crlf": (None, "run", 0),  # written with \r\n, below
        "blank-lines": (lambda L: L[:mid] + ["", "  "] + L[mid:], "run", 0),
        "trailing-spaces": (lambda L: [ln + "  " for ln in L], "run", 0),
        "nan-row": (lambda L: at(L, mid, last_field(lambda v: "nan")), "run", 1),
        "inf-row": (lambda L: at(L, mid, last_field(lambda v: "inf")), "run", 1),
        "nan-rows-5": (
            lambda L: [
                (last_field(lambda v: "NaN")(ln) if h <= i < h + 5 else ln)
                for i, ln in enumerate(L)
            ],
            "run",
            5,
        ),  # fmt: skip
        "time-backwards": (lambda L: L[:mid] + [L[mid + 1], L[mid]] + L[mid + 2 :], "error", 0),
        "time-repeats": (lambda L: L[: mid + 1] + [L[mid]] + L[mid + 1 :], "error", 0),
        "time-1e300-last": (
            lambda L: at(L, len(L) - 1, first_field(lambda v: "1e300")),
            "error",
            0,
        ),  # fmt: skip
        "time-nan": (lambda L: at(L, mid, first_field(lambda v: "nan")), "run", 1),
        "underscore-digits": (lambda L: at(L, mid, last_field(lambda v: "1_000")), "error", 0),
        "arabic-digits": (lambda L: at(L, mid, last_field(lambda v: "١٢٣")), "error", 0),
        "word-in-field": (lambda L: at(L, mid, last_field(lambda v: "abc")), "error", 0),
        "huge-field": (lambda L: at(L, mid, last_field(lambda v: "1" * 200_000)), "error", 0),
        # finite but beyond any sensor or track: skipped and counted, not filtered
        "value-1e250": (lambda L: at(L, mid, last_field(lambda v: "1e250")), "run", 1),
        "extra-field": (lambda L: at(L, mid, lambda ln: ln + ",1"), "error", 0),
        "missing-field": (
            lambda L: at(L, mid, lambda ln: ",".join(ln.split(",")[:-1])),
            "error",
            0,
        ),  # fmt: skip
        # cut after its first field (a cut inside a number reads as a shorter number:
        # nothing can tell that from a real one)
        "truncated-last-line": (lambda L: L[:-1] + [L[-1].split(",")[0] + ","], "error", 0),
        "header-only": (lambda L: L[:h], "error", 0),
        "no-header": (lambda L: L[h:], "error", 0),
        "semicolons": (lambda L: [ln.replace(",", ";") for ln in L], "error", 0),
        "gap-1h": (
            lambda L: (
                L[: len(L) // 2]
                + [first_field(lambda v: repr(float(v) + 3600.0))(ln) for ln in L[len(L) // 2 :]]
            ),
            "error",
            0,
        ),  # fmt: skip
    }


def write_lines(d: Path, src: Path, lines: list[str], crlf=False, enc="utf-8") -> Path:
    dst = d / src.name
    dst.write_bytes(("\r\n" if crlf else "\n").join(lines).encode(enc) + b"\n")
    tag = src.with_name(src.name + ".tag")
    if tag.exists():
        shutil.copy(tag, d / (dst.name + ".tag"))
    return dst


def add_csv_class(b: Builder) -> None:
    slots = [("sim1d", "along-track", "imu"), ("sim1d", "along-track", "gnss"),
             ("sim1d", "along-track", "truth"), ("sim3d", "strapdown", "imu")]  # fmt: skip
    for base, model, slot in slots:
        src = b.bases[base][slot]
        for name, (fn, expect, skipped) in csv_mutations().items():
            if slot == "truth" and name == "gap-1h":
                continue  # a truth with a gap is scored where it has samples
            if slot == "gnss" and name == "gap-1h":
                # an hour's GNSS silence is an outage; the fixes after the IMU's end are
                # left out and counted
                expect, skipped = "run", 1
            if name == "crlf":
                make = (lambda s: lambda d: write_lines(d, s, s.read_text().splitlines(), True))(
                    src
                )
            else:
                make = (lambda s, f: lambda d: write_lines(d, s, f(s.read_text().splitlines())))(
                    src, fn
                )
            b.add("csv", f"{slot}@{base}:{name}", base, model, {slot: make}, expect,
                  names=(lambda s: lambda d: d / s.name)(src), skipped=skipped)  # fmt: skip
        # UTF-16
        make16 = (lambda s: lambda d: write_lines(d, s, s.read_text().splitlines(), enc="utf-16"))(
            src
        )
        b.add("csv", f"{slot}@{base}:utf-16", base, model, {slot: make16}, "error",
              names=(lambda s: lambda d: d / s.name)(src))  # fmt: skip
        make16le = (
            lambda s: lambda d: write_lines(d, s, s.read_text().splitlines(), enc="utf-16-le")
        )(src)
        b.add("csv", f"{slot}@{base}:utf-16-le", base, model, {slot: make16le}, "error",
              names=(lambda s: lambda d: d / s.name)(src))  # fmt: skip


def pos_mutations() -> dict:
    def data_idx(L):
        return [i for i, ln in enumerate(L) if ln.strip() and not ln.startswith("%")]

    def at_data(k, fn):
        def f(L):
            L = list(L)
            i = data_idx(L)[k]
            L[i] = fn(L[i])
            return L

        return f

    def tok(j, v):
        def f(ln):
            t = ln.split()
            t[j] = v
            return " ".join(t)

        return f

    def swap(L):
        L = list(L)
        i = data_idx(L)
        L[i[50]], L[i[51]] = L[i[51]], L[i[50]]
        return L

    def dup(L):
        i = data_idx(L)[50]
        return L[: i + 1] + [L[i]] + L[i + 1 :]

    def day_off(L):
        out = []
        for ln in L:
            if ln.strip() and not ln.startswith("%"):
                t = ln.split()
                y, m, dd = t[0].split("/")
                t[0] = f"{y}/{m}/{int(dd) + 1:02d}"
                ln = " ".join(t)
            out.append(ln)
        return out

    def jump(L):
        L = list(L)
        i = data_idx(L)[len(data_idx(L)) // 2]
        t = L[i].split()
        t[2] = f"{float(t[2]) + 0.09:.9f}"  # 10 km north
        L[i] = " ".join(t)
        return L

    def quality_all(q):
        def f(L):
            return [
                (tok(5, str(q))(ln) if ln.strip() and not ln.startswith("%") else ln) for ln in L
            ]

        return f

    return {
        "nan-lat": (at_data(50, tok(2, "nan")), "run", 1),
        "lat-95": (at_data(50, tok(2, "95.0")), "run", 1),
        "height-1e300": (at_data(50, tok(4, "1e300")), "run", 1),
        "truncated-line": (at_data(50, lambda ln: ln[: len(ln) // 3]), "run", 1),
        "malformed-token": (at_data(50, tok(3, "x1.2")), "run", 1),
        "repeated-epoch": (dup, "run", 1),
        "out-of-order": (swap, "error", 0),
        "truncated-last-line": (lambda L: L[:-1] + [L[-1][: len(L[-1]) // 2]], "run", 1),
        "a-day-off": (day_off, "error", 0),
        "header-only": (lambda L: [ln for ln in L if ln.startswith("%")], "error", 0),
        "no-header": (lambda L: [ln for ln in L if not ln.startswith("%")], "error", 0),
        "one-fix": (
            lambda L: [ln for ln in L if ln.startswith("%")] + [L[data_idx(L)[0]]],
            "error",
            0,
        ),  # fmt: skip
        "all-quality-5": (quality_all(5), "error", 0),
        "jump-10km": (jump, "run", 0),
        "crlf": (None, "run", 0),
        # a reported σ below zero: a damaged fix, not a precise one
        "negative-sigma": (at_data(50, tok(7, "-0.0300")), "run", 1),
        # a velocity that is not finite: the fix is lost to the clock and the mount, counted
        "nan-velocity": (at_data(50, tok(15, "nan")), "run", 1),
    }


def add_pos_class(b: Builder) -> None:
    slots = [("drive", "along-track", "gnss"), ("drive", "strapdown", "gnss"),
             ("sim3d", "strapdown", "gnss"), ("drive", "along-track", "truth")]  # fmt: skip
    for base, model, slot in slots:
        src = b.bases[base][slot]
        for name, (fn, expect, skipped) in pos_mutations().items():
            if base == "sim3d" and name == "all-quality-5":
                continue  # simulated fixes are single-point (Q 5) already
            if slot == "truth" and name in ("all-quality-5", "jump-10km", "one-fix"):
                continue
            if name == "crlf":
                make = (lambda s: lambda d: write_lines(d, s, s.read_text().splitlines(), True))(
                    src
                )
            else:
                make = (lambda s, f: lambda d: write_lines(d, s, f(s.read_text().splitlines())))(
                    src, fn
                )
            files = {slot: make}
            if slot == "gnss" and base == "drive":
                files["truth"] = src  # scored against the untouched fixes
            b.add("pos", f"{slot}@{base}/{model}:{name}", base, model, files, expect,
                  names=(lambda s: lambda d: d / s.name)(src), skipped=skipped)  # fmt: skip
        make16 = (lambda s: lambda d: write_lines(d, s, s.read_text().splitlines(), enc="utf-16"))(
            src
        )
        b.add("pos", f"{slot}@{base}/{model}:utf-16", base, model, {slot: make16}, "error",
              names=(lambda s: lambda d: d / s.name)(src))  # fmt: skip
        make16le = (
            lambda s: lambda d: write_lines(d, s, s.read_text().splitlines(), enc="utf-16-le")
        )(src)
        b.add("pos", f"{slot}@{base}/{model}:utf-16-le", base, model, {slot: make16le},
              "error", names=(lambda s: lambda d: d / s.name)(src))  # fmt: skip


def add_nmea_class(b: Builder) -> None:
    src = b.bases["drive"]["nmea"]

    def bad_checksum(L):
        return [(ln[:-2] + "00" if 100 <= i < 104 else ln) for i, ln in enumerate(L)]

    def stale_gga(L):
        # one GGA from a minute before the log, in the middle: a receiver's stale buffer
        i = len(L) // 2
        first = L[0].split(",")
        hh, mm = int(first[1][:2]), int(first[1][2:4])
        first[1] = f"{hh:02d}{max(mm - 1, 0):02d}{first[1][4:]}"
        return L[:i] + [nmea_sentence(",".join(first)[1:].split("*")[0])] + L[i:]

    def garbage(L):
        return L[:50] + ["hello world", "$GPGGA,garbage*00", "\x00\x01\x02"] + L[50:]

    muts = {
        "clean": (lambda L: L, "run", 0),
        "bad-checksum-4": (bad_checksum, "run", 4),
        "stale-gga": (stale_gga, "run", 1),
        "truncated-last": (lambda L: L[:-1] + [L[-1][: len(L[-1]) // 2]], "run", 1),
        "garbage-lines": (garbage, "run", 1),
        "no-rmc": (lambda L: [ln for ln in L if "RMC" not in ln], "run", 0),
        "every-checksum-bad": (lambda L: [ln[:-2] + "00" for ln in L], "error", 0),
        "empty": (lambda L: [], "error", 0),
    }
    for model in ("along-track", "strapdown"):
        for name, (fn, expect, skipped) in muts.items():
            make = (lambda f: lambda d: write_lines(d, src, f(src.read_text().splitlines())))(fn)
            b.add("nmea", f"{model}:{name}", "drive", model, {"gnss": make,
                  "truth": b.bases["drive"]["gnss"]}, expect,
                  names=lambda d: d / src.name, skipped=skipped)  # fmt: skip


def ubx_frames(data: bytes) -> list[tuple[int, int]]:
    """(offset, length) of each UBX frame."""
    out, i = [], 0
    while True:
        i = data.find(b"\xb5\x62", i)
        if i < 0 or i + 6 > len(data):
            return out
        n = int.from_bytes(data[i + 4 : i + 6], "little")
        if i + 8 + n > len(data):
            return out
        out.append((i, 8 + n))
        i += 8 + n


def add_ubx_class(b: Builder) -> None:
    src = b.bases["walk"]["ubx"]

    def corrupt(k):
        def f(data):
            data = bytearray(data)
            pvt = [o for o, n in ubx_frames(bytes(data)) if data[o + 2 : o + 4] == b"\x01\x07"]
            for o in pvt[20 : 20 + k]:
                data[o + 20] ^= 0xFF  # a payload byte: the checksum no longer matches
            return bytes(data)

        return f

    def zero_len(data):
        pvt = [o for o, n in ubx_frames(data) if data[o + 2 : o + 4] == b"\x01\x07"]
        o = pvt[30]
        frame = b"\xb5\x62\x01\x07\x00\x00"
        ck_a = ck_b = 0
        for x in frame[2:]:
            ck_a = (ck_a + x) & 0xFF
            ck_b = (ck_b + ck_a) & 0xFF
        return data[:o] + frame + bytes([ck_a, ck_b]) + data[o:]

    def long_len(data):
        data = bytearray(data)
        o = [o for o, n in ubx_frames(bytes(data)) if data[o + 2 : o + 4] == b"\x01\x07"][20]
        data[o + 4 : o + 6] = (3000).to_bytes(2, "little")
        return bytes(data)

    def cut_bytes(data):
        pvt = [o for o, n in ubx_frames(data) if data[o + 2 : o + 4] == b"\x01\x07"]
        return data[: pvt[40] + 3] + data[pvt[52] + 10 :]

    muts = {
        "clean": (lambda x: x, "run", 0),
        "bad-checksum-3": (corrupt(3), "run", 3),
        "nav-pvt-length-0": (zero_len, "run", 1),
        "truncated-half": (lambda x: x[: len(x) // 2], "run", 0),
        "truncated-last-frame": (lambda x: x[:-5], "run", 0),
        "random-bytes": (
            lambda x: x[:50000] + random.Random(1).randbytes(3000) + x[50000:],
            "run",
            0,
        ),  # fmt: skip
        "empty": (lambda x: b"", "error", 0),
        # a length field that swallows the frames after it, and bytes cut out of the stream:
        # every NAV-PVT epoch lost is counted (2 and 13), not the one framing error
        "length-field-3000": (long_len, "run", 2),
        "bytes-cut": (cut_bytes, "run", 13),
    }
    for model in ("along-track", "strapdown"):
        for name, (fn, expect, skipped) in muts.items():
            b.add("ubx", f"{model}:{name}", "walk", model, {"gnss": raw_mutant(src, fn)},
                  expect, names=lambda d: d / src.name, skipped=skipped)  # fmt: skip


def add_path_class(b: Builder) -> None:
    for base, model in (("sim1d", "along-track"), ("drive", "along-track"),
                        ("drive", "strapdown"), ("sim3d", "strapdown")):  # fmt: skip
        for slot in ("imu", "gnss", "truth"):
            src = b.bases[base][slot]
            for kind in ("missing", "directory", "symlink-loop", "empty"):
                maker = path_kind(kind, src)
                b.add("path", f"{slot}@{base}/{model}:{kind}", base, model, {slot: maker},
                      "error", names="@" + slot)  # fmt: skip
    for model in ("along-track", "strapdown"):
        base = "drive"
        for kind in ("missing", "directory", "garbage-toml"):

            def mk(d, kind=kind):
                p = d / "cfg.toml"
                if kind == "missing":
                    return d / "nope.toml"
                if kind == "directory":
                    p.mkdir()
                else:
                    p.write_text("[imu\nformat = \n")
                return p

            b.add("path", f"config/{model}:{kind}", base, model, {"config": mk}, "error",
                  names="@config")  # fmt: skip


def add_out_class(b: Builder) -> None:
    bases = b.bases

    def outs(d: Path) -> dict[str, Path]:
        (d / "afile").write_text("x")
        return {
            "a-file": d / "afile",
            "under-a-file": d / "afile" / "sub",
            "dev-null": Path("/dev/null"),
            "in-proc": Path("/proc/pfnav_out"),
        }

    cmds = {
        "run-1d": lambda o: ["run", "--imu", str(bases["sim1d"]["imu"]), "--gnss",
                             str(bases["sim1d"]["gnss"]), "--out", str(o), "--filter", "ekf"],
        "run-3d": lambda o: ["run", "--model", "strapdown", "--imu", str(bases["sim3d"]["imu"]),
                             "--gnss", str(bases["sim3d"]["gnss"]), "--out", str(o)],
        "simulate": lambda o: ["simulate", "--out", str(o), "--duration", "20"],
        "simulate-3d": lambda o: ["simulate", "--model", "strapdown", "--out", str(o),
                                  "--duration", "60"],
        "demo": lambda o: ["demo", "--out", str(o)],
        "compare": lambda o: ["compare", "--out", str(o), "--runs", "1", "--serial",
                              "--particles", "10", "--rbpf-particles", "5"],
    }  # fmt: skip
    for cname, fn in cmds.items():
        for kind in ("a-file", "under-a-file", "dev-null", "in-proc"):
            b.add_cmd("out", f"{cname}:{kind}", (lambda f, k: lambda d: f(outs(d)[k]))(fn, kind),
                      "error", names=(lambda k: lambda d: outs(d)[k])(kind))  # fmt: skip
    # the input file itself as --out
    for model, base in (("along-track", "sim1d"), ("strapdown", "sim3d")):

        def args(d, base=base, model=model):
            imu = d / "imu.csv"
            shutil.copy(bases[base]["imu"], imu)
            return ["run", "--model", model, "--imu", str(imu), "--gnss",
                    str(bases[base]["gnss"]), "--out", str(imu), "--filter", "ekf"]  # fmt: skip

        b.add_cmd("out", f"run-{model}:the-imu-file", args, "error",
                  names=lambda d: d / "imu.csv")  # fmt: skip


def add_sensor_class(b: Builder) -> None:
    sim = b.bases["sim3d"]

    def generic(fn):
        def make(d: Path) -> Path:
            lines = sim["imu"].read_text().splitlines()
            return write_lines(d, sim["imu"], [lines[0]] + fn(lines[1:]))

        return make

    def zero(L):
        return [ln.split(",")[0] + ",0,0,0,0,0,0" for ln in L]

    def rail(L):
        out = []
        for ln in L:
            t = ln.split(",")
            out.append(",".join([t[0]] + ["156.9", "-156.9", "156.9", "34.9", "34.9", "-34.9"]))
        return out

    def shift(dt):
        return lambda L: [",".join([repr(float(ln.split(",")[0]) + dt)] + ln.split(",")[1:])
                          for ln in L]  # fmt: skip

    def gap(L):
        k = len(L) // 2
        return L[:k] + shift(3600.0)(L[k:])

    def pos_shift(src, days):
        def make(d):
            def f(L):
                out = []
                for ln in L:
                    if ln.strip() and not ln.startswith("%"):
                        t = ln.split()
                        y, m, dd = t[0].split("/")
                        t[0] = f"{y}/{m}/{int(dd) + days:02d}"
                        ln = " ".join(t)
                    out.append(ln)
                return out

            return write_lines(d, src, f(src.read_text().splitlines()))

        return make

    for model in ("strapdown", "along-track"):
        b.add("sensor", f"imu-all-zero/{model}", "sim3d", model, {"imu": generic(zero)},
              "error", names=lambda d: d / "imu.csv")  # fmt: skip
        b.add("sensor", f"imu-saturated/{model}", "sim3d", model, {"imu": generic(rail)},
              "error", names=lambda d: d / "imu.csv")  # fmt: skip
        b.add("sensor", f"imu-gap-1h/{model}", "sim3d", model, {"imu": generic(gap)},
              "error", names=lambda d: d / "imu.csv")  # fmt: skip
        b.add("sensor", f"imu-a-day-late/{model}", "sim3d", model,
              {"imu": generic(shift(86400.0))}, "error", names=lambda d: d / "imu.csv")  # fmt: skip
        b.add("sensor", f"truth-a-day-late/{model}", "sim3d", model,
              {"truth": pos_shift(sim["truth"], 1)}, "error",
              names=lambda d: d / "truth.pos")  # fmt: skip
        b.add("sensor", f"gnss-a-day-late/{model}", "sim3d", model,
              {"gnss": pos_shift(sim["gnss"], 1)}, "error",
              names=lambda d: d / "gnss.pos")  # fmt: skip
    # the drive's own timetag log: a dead sensor and a log cut short
    drv = b.bases["drive"]
    for model in ("strapdown", "along-track"):

        def dead(L):
            return [",".join(["0", "0", "0", "0", "0", "0", ln.split(",")[6]]) for ln in L]

        b.add("sensor", f"drive-imu-dead/{model}", "drive", model,
              {"imu": text_mutant(drv["imu"], dead)}, "error",
              names=lambda d: d / "imu.csv")  # fmt: skip


def add_config_class(b: Builder) -> None:
    bad = {
        "gnss_sigma_inf": "[model]\ngnss_sigma_m = inf\n",
        "gnss_sigma_nan": "[model]\ngnss_sigma_m = nan\n",
        "gnss_sigma_negative": "[model]\ngnss_sigma_m = -1.0\n",
        "snapshots_out_of_range": "[filter]\nsnapshots_s = [-5.0, 1e9]\n",
        "lever_arm_one_value": "[strapdown]\nlever_arm_frd_m = [0.0]\n",
        "axes_repeated": '[imu]\naxes = "+x,+x,+z"\n',
        "particles_zero": "[filter]\nparticles = 0\n",
        "unknown_key": "[filter]\nparticels = 10\n",
        "wrong_type": '[filter]\nparticles = "many"\n',
        "acc_noise_inf": "[strapdown]\nacc_noise_density = inf\n",
    }
    for name, text in bad.items():

        def mk(d, text=text):
            p = d / "bad.toml"
            p.write_text(text)
            return p

        b.add_cmd("config", f"pfnav-config:{name}", lambda d, mk=mk: ["config", str(mk(d))],
                  "error", names=lambda d: d / "bad.toml")  # fmt: skip
        for model, base in (("along-track", "sim1d"), ("strapdown", "sim3d")):
            b.add("config", f"run-{model}:{name}", base, model, {"config": mk}, "error",
                  names=lambda d: d / "bad.toml")  # fmt: skip


def add_option_class(b: Builder) -> None:
    s1, s3 = b.bases["sim1d"], b.bases["sim3d"]
    opt = [
        ("particles-0", "sim1d", "along-track", ["--particles", "0", "--filter", "pf"]),
        ("particles-negative", "sim1d", "along-track", ["--particles", "-3", "--filter", "pf"]),
        ("particles-word", "sim1d", "along-track", ["--particles", "abc"]),
        ("particles-1e7", "sim1d", "along-track", ["--particles", "1e7"]),
        (
            "rbpf-particles-1e7",
            "sim3d",
            "strapdown",
            ["--particles", "10000000", "--filter", "rbpf"],
        ),  # fmt: skip
        ("degrade-inf", "drive", "along-track", ["--gnss-degrade", "inf"]),
        ("degrade-negative", "drive", "strapdown", ["--gnss-degrade", "-1"]),
        ("degrade-word", "drive", "along-track", ["--gnss-degrade", "two"]),
        ("degrade-tau-nan", "drive", "strapdown", ["--gnss-degrade", "2:nan"]),
        ("degrade-on-csv", "sim1d", "along-track", ["--gnss-degrade", "2"]),
        ("outage-word", "sim1d", "along-track", ["--outage", "ten"]),
        ("outage-no-length", "sim3d", "strapdown", ["--outage", "10"]),
        ("outage-negative", "sim1d", "along-track", ["--outage", "-5:10"]),
        ("outage-beyond-end", "sim3d", "strapdown", ["--outage", "1e9:10"]),
        ("outage-zero-length", "sim1d", "along-track", ["--outage", "10:0"]),
        ("proposal-with-strapdown", "sim3d", "strapdown", ["--proposal", "prior"]),
        ("scenario-with-strapdown", "sim3d", "strapdown", ["--scenario", "paper"]),
        ("gnss-format-on-csv", "sim1d", "along-track", ["--gnss-format", "rtklib"]),
        ("imu-format-timetag-on-csv", "sim1d", "along-track", ["--imu-format", "csv-timetag"]),
        ("imu-format-bogus", "sim3d", "strapdown", ["--imu-format", "bogus"]),
        ("from-after-to", "drive", "along-track", ["--from", "100", "--to", "50"]),
        ("from-beyond-end", "drive", "strapdown", ["--from", "1e6"]),
        ("from-on-csv", "sim1d", "along-track", ["--from", "10"]),
        ("model-bogus", "sim1d", "bogus", []),
        ("filter-bogus-1d", "sim1d", "along-track", ["--filter", "kalman"]),
        ("filter-bogus-3d", "sim3d", "strapdown", ["--filter", "pf"]),
        ("seed-negative", "sim1d", "along-track", ["--seed", "-1", "--filter", "pf"]),
        # values accepted that cannot be right, and options the filter does not use
        ("degrade-1e6", "drive", "along-track", ["--gnss-degrade", "1e6"]),
        ("degrade-tau-1e9", "drive", "strapdown", ["--gnss-degrade", "2:1e9"]),
        ("particles-1e7-pf", "sim1d", "along-track", ["--particles", "10000000", "--filter", "pf"]),
        (
            "particles-1e7-rbpf",
            "sim1d",
            "along-track",
            ["--particles", "10000000", "--filter", "rbpf"],
        ),
        (
            "smooth-particles-2e6",
            "sim1d",
            "along-track",
            ["--particles", "2000000", "--filter", "pf", "--smooth"],
        ),
        ("particles-with-ekf", "sim1d", "along-track", ["--particles", "50"]),
        ("particles-with-3d-ekf", "sim3d", "strapdown", ["--particles", "50"]),
        ("seed-with-ekf", "sim1d", "along-track", ["--seed", "3"]),
        ("seed-with-3d-ekf", "sim3d", "strapdown", ["--seed", "3"]),
        ("proposal-with-rbpf", "sim1d", "along-track", ["--proposal", "prior", "--filter", "rbpf"]),
        ("proposal-with-ekf", "sim1d", "along-track", ["--proposal", "prior"]),
    ]
    for name, base, model, extra in opt:
        b.add("option", name, base, model, {}, "error", names=None, extra=extra)
    b.add_cmd("option", "simulate-seed-negative",
              lambda d: ["simulate", "--out", str(d / "o"), "--seed", "-1"])  # fmt: skip
    for v in ("1e9", "-5", "nan", "0"):
        b.add_cmd("option", f"simulate-duration-{v}",
                  lambda d, v=v: ["simulate", "--out", str(d / "o"), "--duration", v])  # fmt: skip
        b.add_cmd("option", f"simulate-3d-duration-{v}",
                  lambda d, v=v: ["simulate", "--model", "strapdown", "--out", str(d / "o"),
                                  "--duration", v])  # fmt: skip
    for name, args in (("runs-0", ["--runs", "0"]), ("scenario-bogus", ["--scenario", "x"]),
                       ("particles-0", ["--particles", "0"]),
                       ("outage-word", ["--outage", "x"])):  # fmt: skip
        b.add_cmd("option", f"compare-{name}",
                  lambda d, a=args: ["compare", "--out", str(d / "o"), "--serial", *a])  # fmt: skip
    del s1, s3


def add_controls(b: Builder) -> None:
    for base, models in (("sim1d", ("along-track",)), ("sim3d", ("strapdown", "along-track")),
                         ("drive", ("along-track", "strapdown")),
                         ("walk", ("along-track", "strapdown"))):  # fmt: skip
        for model in models:
            b.add("control", f"{base}/{model}", base, model, {}, "run")
            if base in ("drive", "walk"):
                b.add("control", f"{base}/{model}:default-filter", base, model, {}, "run",
                      extra=["--filter", "rbpf" if model == "strapdown" else "pf",
                             "--particles", "50"])  # fmt: skip
    for gname in ("nmea",):
        b.add("control", f"drive/{gname}", "drive", "strapdown",
              {"gnss": b.bases["drive"][gname]}, "run")  # fmt: skip
    b.add("control", "walk/ubx", "walk", "strapdown", {"gnss": b.bases["walk"]["ubx"]}, "run")


def build_cases(work: Path) -> list[Case]:
    b = Builder(work, build_bases(work))
    for add in (add_controls, add_path_class, add_out_class, add_csv_class, add_pos_class,
                add_nmea_class, add_ubx_class, add_sensor_class, add_config_class,
                add_option_class):  # fmt: skip
        add(b)
    return b.cases


# ---------------------------------------------------------------- running and classing


def _limit():
    import resource

    lim = 6 * 1024**3
    resource.setrlimit(resource.RLIMIT_AS, (lim, lim))


def total_skipped(summary: dict) -> int:
    n = 0
    for key in ("samples", "input_counts"):
        sec = summary.get(key) or {}
        for part in sec.values():
            if isinstance(part, dict):
                n += sum(v for v in (part.get("skipped") or {}).values() if isinstance(v, int))
    return n


def finite_csv(path: Path) -> bool:
    """Every state finite; the error against the truth is NaN where the truth has no sample
    (the campaign's drive base has its truth cut shorter than its IMU: 18 % of its rows), so
    it only has to be scored somewhere."""
    with open(path) as fh:
        r = csv.reader(fh)
        header = next(r)
        err = header.index("error_position_m") if "error_position_m" in header else -1
        rows = scored = 0
        for row in r:
            rows += 1
            for j, v in enumerate(row):
                if j == err:
                    scored += math.isfinite(float(v))
                elif not math.isfinite(float(v)):
                    return False
    return err < 0 or rows == 0 or scored > 0


def classify(c: Case, rc: int, err: str, timed_out: bool) -> tuple[str, str]:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    if timed_out:
        return "traceback", "hang (180 s)"
    if "Traceback" in err or rc not in (0, 2):
        last = lines[-1] if lines else f"exit {rc}"
        return "traceback", last[:160]
    if rc == 2:
        msg = lines[0] if lines else ""
        if c.expect == "run":
            return "refused", msg[:160]
        if len(lines) != 1 or not msg.startswith("pfnav: error:"):
            return "misleading", f"{len(lines)} lines: {' | '.join(lines[:3])[:160]}"
        if c.names is not None and c.names not in msg and Path(c.names).name not in msg:
            return "misleading", f"does not name {Path(c.names).name}: {msg[:140]}"
        return "ok error", msg[:160]
    # exit 0
    if c.expect == "error":
        return "accepted", (lines[-1] if lines else "exit 0")[:160]
    if c.out is None:
        return "ok run", ""
    try:
        summary = json.loads((c.out / "summary.json").read_text())
        for name in ("track.geojson",):
            if (c.out / name).exists():
                json.loads((c.out / name).read_text())
    except (OSError, ValueError) as e:
        return "garbage", f"invalid output: {e}"[:160]
    if not finite_csv(c.out / "solution.csv"):
        return "garbage", "non-finite values in solution.csv"
    text = json.dumps(summary)
    if re.search(r"NaN|Infinity", text):
        return "garbage", "NaN/inf in summary.json"
    if c.skipped and total_skipped(summary) < c.skipped:
        return "silent loss", f"{total_skipped(summary)} skipped counted of {c.skipped} broken"
    return "ok run", ""


def run_case(c: Case) -> dict:
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "COLUMNS": "200"}
    tic = time.perf_counter()
    try:
        p = subprocess.run(
            [PY, "-m", "pfnav.cli", *c.args], capture_output=True, text=True, timeout=180,
            env=env, preexec_fn=_limit, errors="replace",
        )  # fmt: skip
        rc, err, to = p.returncode, p.stderr + ("" if p.returncode == 0 else p.stdout[-0:]), False
    except subprocess.TimeoutExpired:
        rc, err, to = -1, "", True
    outcome, detail = classify(c, rc, err, to)
    return {
        "class": c.klass,
        "case": c.name,
        "expect": c.expect,
        "outcome": outcome,
        "detail": " ".join(detail.split()),
        "seconds": round(time.perf_counter() - tic, 1),
    }


OUTCOMES = ("ok error", "ok run", "traceback", "garbage", "silent loss", "misleading",
            "accepted", "refused")  # fmt: skip


def table(rows: list[dict]) -> str:
    by = defaultdict(Counter)
    for r in rows:
        by[r["class"]][r["outcome"]] += 1
        by["all"][r["outcome"]] += 1
    head = "| class | cases | " + " | ".join(OUTCOMES) + " |"
    out = [head, "|" + "---|" * (len(OUTCOMES) + 2)]
    for k in sorted(by, key=lambda k: (k == "all", k)):
        n = sum(by[k].values())
        out.append(f"| {k} | {n} | " + " | ".join(str(by[k][o]) for o in OUTCOMES) + " |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/pfnav_hostile"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", default=None, help="run one class")
    ap.add_argument("--save", type=Path, default=None, help="write the results as CSV")
    ap.add_argument("--before", type=Path, default=None, help="a saved earlier campaign")
    ap.add_argument("--list", action="store_true", help="list the cases and stop")
    args = ap.parse_args()
    cases = build_cases(args.work)
    if args.only:
        cases = [c for c in cases if c.klass == args.only]
    if args.list:
        for c in cases:
            print(c.klass, c.name, c.expect, " ".join(c.args))
        return
    tic = time.perf_counter()
    with ThreadPoolExecutor(args.jobs) as ex:
        rows = list(ex.map(run_case, cases))
    print(f"{len(rows)} cases in {time.perf_counter() - tic:.0f} s\n")
    print(table(rows))
    bad = [r for r in rows if r["outcome"] not in ("ok error", "ok run")]
    if bad:
        print("\nnot as promised:")
        for r in bad:
            print(f"  [{r['outcome']}] {r['class']} {r['case']}: {r['detail']}")
    if args.save:
        with open(args.save, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    if args.before:
        old = {(r["class"], r["case"]): r["outcome"] for r in csv.DictReader(open(args.before))}
        moves = Counter((r["class"], old.get((r["class"], r["case"]), "new"), r["outcome"])
                        for r in rows)  # fmt: skip
        print("\n| class | before | after | cases |\n|---|---|---|---|")
        for (k, a, b), n in sorted(moves.items()):
            print(f"| {k} | {a} | {b} | {n} |")


if __name__ == "__main__":
    main()
