"""What pfnav may write, replace and remove in an output folder.

Every command that writes keeps a manifest in its output folder (``pfnav-manifest.json``): each
file it wrote, relative to the folder, with its SHA-256, its size and the command that wrote
it. A file may be replaced or removed only if the manifest lists it and its hash still
matches, i.e. pfnav wrote it and nobody changed it since. Anything else at a path a command is
about to write is a clash, refused in one line before any work; so is an output path that is
one of the command's inputs.

The API, in the order a command uses it:

- :func:`plan_output` — before any work: the folder is made and checked writable, the files
  the command may write (``files``) are checked for clashes, the inputs for lying among them.
- :meth:`OutputDir.writing` / :meth:`OutputDir.write_text` / :meth:`OutputDir.staging` — every
  write: to a temporary file beside its target, moved over it with :func:`os.replace` (a reader
  never sees half a file), then hashed into the manifest.
- :meth:`OutputDir.remove_stale` — once the command's files are written: files of its
  ``family`` (all it ever writes, whatever its options) that an earlier run left, unchanged,
  and that this one did not write are removed, so that they do not pass for this run's; an
  input is never removed.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import shutil
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path, PurePosixPath

from pfnav.io.text import InputError

MANIFEST = "pfnav-manifest.json"
MANIFEST_FORMAT = 1
# the command line of this process, as the CLI received it (recorded beside each file)
_command_line: str | None = None


class OutputClash(InputError):
    """A file in the way of an output: not pfnav's, changed since pfnav wrote it, or an
    input of the same command. One line naming the file."""


def set_command_line(args: Iterable[str]) -> None:
    """Record the command line (``pfnav`` and its arguments) for the manifests this process
    writes; the CLI calls it once."""
    global _command_line
    _command_line = " ".join(["pfnav", *(str(a) for a in args)])


def sha256_of(path: Path) -> str:
    """The file's SHA-256 (hex), read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _rel(name: str) -> str:
    """A relative POSIX path inside the folder; anything else is pfnav's own bug."""
    p = PurePosixPath(name)
    if p.is_absolute() or ".." in p.parts or not p.parts:
        raise ValueError(f"output name {name!r} is not a path inside the output folder")
    return p.as_posix()


def read_manifest(root: Path) -> dict[str, dict]:
    """The files the manifest in ``root`` lists (``{}`` without one).

    Raises
    ------
    OutputClash
        A ``pfnav-manifest.json`` that is not one pfnav wrote."""
    path = root / MANIFEST
    if not path.exists() and not path.is_symlink():
        return {}
    why = None
    try:
        if path.is_symlink() or not path.is_file():
            raise ValueError("not a file")
        doc = json.loads(path.read_text(encoding="utf-8"))
        files = doc.get("files") if isinstance(doc, dict) else None
        if doc.get("pfnav_manifest") != MANIFEST_FORMAT or not isinstance(files, dict):
            raise ValueError("no pfnav file list")
        ok = {}
        for name, entry in files.items():
            if isinstance(entry, dict) and isinstance(entry.get("sha256"), str):
                try:
                    ok[_rel(name)] = entry
                except ValueError:
                    continue  # a path outside the folder is never pfnav's to touch
        return ok
    except (OSError, UnicodeError, ValueError, AttributeError) as e:
        why = str(e) or type(e).__name__
    raise OutputClash(
        f"{path}: exists and is not a manifest pfnav wrote ({why}); move it or choose another --out"
    )


class OutputDir:
    """An output folder planned by :func:`plan_output`: what the command may write there,
    what pfnav owns there, and what it has written so far.

    Attributes
    ----------
    root : Path
        The folder.
    command : str
        The pfnav command writing (``run``, ``demo``, ``compare``, ...).
    planned : frozenset of str
        Paths (relative, POSIX) this command may write; checked free before any work.
    family : frozenset of str
        Every path this command ever writes; :meth:`remove_stale` removes those of them an
        earlier run left that this one did not write.
    written : list of str
        Paths written so far, in order.
    """

    def __init__(
        self,
        root: Path,
        command: str,
        planned: Iterable[str],
        family: Iterable[str],
        inputs: Iterable[Path],
        manifest: dict[str, dict],
    ) -> None:
        self.root = root
        self.command = command
        self.planned = frozenset(_rel(n) for n in planned)
        self.family = frozenset(_rel(n) for n in family) | self.planned
        self.inputs = frozenset(inputs)
        self.manifest = manifest
        self.written: list[str] = []

    def path(self, name: str) -> Path:
        """Where ``name`` (relative) goes."""
        return self.root / _rel(name)

    def _check_planned(self, name: str) -> str:
        rel = _rel(name)
        if rel not in self.planned:
            # every write is planned, so that its clash was checked before any work
            raise RuntimeError(f"{self.command}: {rel} was not planned before the work")
        return rel

    @contextmanager
    def writing(self, name: str) -> Iterator[Path]:
        """Yield a temporary path (same folder, same suffix, so writers that go by it still
        do) to write ``name`` to; on success it replaces ``name`` and its hash is recorded,
        on failure it is removed."""
        rel = self._check_planned(name)
        final = self.root / rel
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = final.with_name(
            f".{final.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp{final.suffix}"
        )
        try:
            yield tmp
            self._install(tmp, rel)
        finally:
            tmp.unlink(missing_ok=True)

    def _install(self, tmp: Path, rel: str) -> None:
        final = self.root / rel
        if (
            rel not in self.written
            and (final.exists() or final.is_symlink())
            and not self.owns(rel)
        ):
            # checked free before the work, but something put a file there since: never lost
            raise OutputClash(_clash_line(self.root, [(rel, "appeared during the run")]))
        digest, size = sha256_of(tmp), tmp.stat().st_size
        os.replace(tmp, final)
        self.manifest[rel] = {
            "sha256": digest,
            "bytes": size,
            "command": _command_line or f"pfnav {self.command}",
            "written_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        }
        if rel not in self.written:
            self.written.append(rel)
        self._save()

    def write_text(self, name: str, text: str) -> Path:
        """Write ``text`` (UTF-8) as ``name``; returns its path."""
        with self.writing(name) as tmp:
            tmp.write_text(text, encoding="utf-8")
        return self.path(name)

    def write_with(self, name: str, writer: Callable[[Path], object]) -> Path:
        """``writer(path)`` writes ``name`` (any path-taking writer: CSV, Parquet, a figure)."""
        with self.writing(name) as tmp:
            writer(tmp)
        return self.path(name)

    @contextmanager
    def staging(self, folder: str = "") -> Iterator[Path]:
        """Yield an empty temporary folder for a writer that writes several files into a
        folder of its choosing (the figures); each file it leaves there then goes into
        ``folder`` (relative) as :meth:`writing` would put it."""
        # inside the target folder, so that each move is a rename on one file system
        tmp = self.root / folder / f".pfnav-staging-{os.getpid()}-{secrets.token_hex(4)}"
        tmp.mkdir(parents=True)
        try:
            yield tmp
            for f in sorted(tmp.iterdir()):
                if f.is_file():
                    rel = self._check_planned(f"{folder}/{f.name}" if folder else f.name)
                    self._install(f, rel)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def owns(self, rel: str) -> bool:
        """True when the manifest lists ``rel`` and the file there is still as pfnav wrote it."""
        entry = self.manifest.get(rel)
        p = self.root / rel
        if entry is None or p.is_symlink() or not p.is_file():
            return False
        try:
            return sha256_of(p) == entry["sha256"]
        except OSError:
            return False

    def remove_stale(self) -> list[str]:
        """Remove what an earlier run of the command's family left and this one did not
        write (if unchanged, and never an input); forget the family's entries whose file is
        gone or changed. Returns the paths removed."""
        removed = []
        for rel in sorted(self.family - set(self.written)):
            if rel not in self.manifest:
                continue
            p = self.root / rel
            if p.resolve() in self.inputs:
                continue  # an input stays, and stays pfnav's
            if self.owns(rel):
                p.unlink()
                removed.append(rel)
            # gone, or changed by the user (no longer pfnav's): not listed any more
            del self.manifest[rel]
        self._save()
        return removed

    def _save(self) -> None:
        doc = {
            "pfnav_manifest": MANIFEST_FORMAT,
            "about": "the files pfnav wrote in this folder, with their SHA-256; pfnav replaces "
            "or removes a file only if it is listed here and unchanged",
            "files": dict(sorted(self.manifest.items())),
        }
        final = self.root / MANIFEST
        tmp = final.with_name(f".{MANIFEST}.{os.getpid()}-{secrets.token_hex(4)}.tmp")
        try:
            tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
            os.replace(tmp, final)
        finally:
            tmp.unlink(missing_ok=True)


def _clash_line(root: Path, clashes: list[tuple[str, str]]) -> str:
    rel, why = clashes[0]
    more = ""
    if len(clashes) > 1:
        rest = [r for r, _ in clashes[1:]]
        shown = ", ".join(rest[:4]) + (", …" if len(rest) > 4 else "")
        more = f" (and {len(rest)} more in the way: {shown})"
    return f"{root / rel}: {why}; move it or choose another --out{more}"


def plan_output(
    out: str | Path,
    command: str,
    files: Iterable[str],
    inputs: Iterable[str | Path | None] = (),
    family: Iterable[str] = (),
) -> OutputDir:
    """Check the output folder ``out`` before any work: made and writable
    (:func:`pfnav.io.writers.prepare_output_dir`), every path of ``files`` free (absent, or
    pfnav's and unchanged), no input among the paths the command may write or remove.

    Parameters
    ----------
    out : path of the output folder
    command : the pfnav command (recorded in the manifest)
    files : paths, relative to ``out``, this run may write
    inputs : the run's input files (``None`` entries are skipped)
    family : every path the command ever writes (its options aside); those of them an
        earlier run left are removed by :meth:`OutputDir.remove_stale` unless this run writes them

    Raises
    ------
    OutputClash
        One line naming the first file in the way (and how many more there are).
    InputError
        The folder cannot be written.
    """
    from pfnav.io.writers import prepare_output_dir

    ins = [Path(f) for f in inputs if f is not None]
    root = prepare_output_dir(out, tuple(ins))
    manifest = read_manifest(root)
    od = OutputDir(root, command, files, family, {p.resolve() for p in ins}, manifest)
    # an input is never written over nor removed: not at an output's path, nor the manifest
    touched = {(root / rel).resolve(): rel for rel in sorted(od.family) + [MANIFEST]}
    for f in ins:
        rel = touched.get(f.resolve())
        if rel is not None and (rel in od.planned or rel == MANIFEST):
            raise OutputClash(
                f"{f}: an input of this run, and pfnav {command} would write its {rel} there; "
                "choose another --out (or keep the input elsewhere)"
            )
    clashes = []
    for rel in sorted(od.planned):
        p = root / rel
        for parent in PurePosixPath(rel).parents:
            q = root / parent
            if parent.parts and (q.is_symlink() or q.exists()) and not q.is_dir():
                clashes.append((parent.as_posix(), "exists and is not a folder"))
        if not p.exists() and not p.is_symlink():
            continue
        if p.is_dir() and not p.is_symlink():
            clashes.append((rel, "is a folder, where pfnav writes a file"))
        elif rel not in manifest:
            # a folder without one may be an older pfnav's: say so, the fix is the same
            bare = "" if (root / MANIFEST).exists() else f" (no {MANIFEST} here)"
            clashes.append((rel, "exists and was not written by pfnav" + bare))
        elif not od.owns(rel):
            clashes.append((rel, "pfnav wrote it, but it was changed since"))
    if clashes:
        seen: dict[str, str] = {}
        for rel, why in clashes:
            seen.setdefault(rel, why)
        raise OutputClash(_clash_line(root, list(seen.items())))
    return od
