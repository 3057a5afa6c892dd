"""A run owns its results folder: a lock, a staging folder swapped in when the run finished, resume files kept.

Every experiment run (:meth:`flycompile.experiments.base.Experiment.run`, ``flycompile run ... -o DIR``) and every
run of the imitation study (:mod:`flycompile.rl.study.runner`) goes through :func:`open_folder`.  For a target
``PARENT/NAME`` it uses, beside the target (same filesystem, so every step is one ``rename``):

``PARENT/.NAME.lock``
    the lock.  ``fcntl.flock`` on it (``msvcrt.locking`` on Windows): the OS releases it when the holder dies,
    even by ``kill -9``, so a stale lock never blocks; the holder's pid, host and start time are written into it
    for the message a second run gets (:class:`FolderInUse`, exit 1).  Removed when the run ends; one still on
    disk when a run takes the lock was left by a run that was killed, and is taken over (with a note).
    Where neither call exists the lock is the file's exclusive creation, and a stale one must be deleted by hand
    (the message says so).  Locks on network filesystems are only as good as the server's ``flock``.
``PARENT/.NAME.partial/``
    the staging folder the run writes into (the ``outdir`` an experiment's ``_run`` receives).  Only a finished
    run (``summary.json`` and the report written) replaces the target, so a killed or failed run leaves the
    previous results as they were, and a rerun with fewer outputs leaves none of the old ones.
``PARENT/.NAME.ready/``, ``PARENT/.NAME.old/``
    the swap: the finished staging folder is renamed ``.ready`` (from then on it is known complete), the old
    target ``.old``, ``.ready`` the target, and ``.old`` is deleted.  The next run into the folder finishes an
    interrupted swap first (:func:`recover`): at every moment the target or ``.ready`` holds complete results.

Resume.  An experiment declares the files a resumed run continues from (``resume_files``, e.g. fit's
``checkpoints``, imitate's ``checkpoints`` and ``eval.csv``).  A run that is killed or fails keeps its staging
folder when it holds any of them; a resumed run (``resume=True``) continues there, with the other files of the
killed run removed; without resume a stale staging folder is discarded.  A resume of a *finished* run (e.g. an
imitate run extended to more steps) starts its staging folder as hard links to the finished run's resume files
(copies where the filesystem has no hard links): writers must replace these files (flycompile.io's atomic
writes do), never modify them in place, or the finished results would change with them.

Refused (exit 1): a target that is a file; the current folder, any of its parents, or the home folder (a swap
would move the folder a shell stands in, or everything under home), even with ``overwrite``; a non-empty folder
that is not a flycompile results folder (no ``summary.json`` of a run) unless ``overwrite`` is given.

Durability: files are not fsync'ed; a killed process loses nothing the OS has been handed, a power cut may.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import glob
import json
import os
import shutil
import socket
import sys
from pathlib import Path
from typing import Iterable, Iterator, Optional

from flycompile.errors import FlycompileError

__all__ = ["FolderInUse", "FolderLock", "ResultsFolder", "open_folder", "staging_path", "committed", "recover",
           "is_results_folder", "check_target", "check_inputs", "SUMMARY"]

SUMMARY = "summary.json"  # written by every run (Experiment.run): the mark of a flycompile results folder

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None
try:  # Windows
    import msvcrt
except ImportError:
    msvcrt = None


def _beside(target: Path, suffix: str) -> Path:
    return target.parent / f".{target.name}.{suffix}"


def staging_path(target: str | Path) -> Path:
    """The staging folder of ``target``: where a run into it writes, and where a killed run's resume files stay."""
    return _beside(Path(target), "partial")


def into_staging(path: str | Path, staging: Path) -> Path:
    """``path`` itself, or, when it lies inside the target whose staging folder is ``staging``, the same place inside
    ``staging``: a file a run writes into its own target folder must go into the staging folder, or the swap at the
    end of the run (:meth:`ResultsFolder.commit`) replaces the folder and the file with it."""
    path, staging = Path(path), Path(staging)
    target = staging.parent / staging.name[1:].removesuffix(".partial")
    if staging_path(target) != staging:  # not a staging folder
        return path
    try:
        return staging / path.resolve().relative_to(target.resolve())
    except ValueError:
        return path


def lock_path(target: str | Path) -> Path:
    return _beside(Path(target), "lock")


def committed(target: str | Path) -> Optional[Path]:
    """The folder holding ``target``'s newest complete results, without changing anything: ``target``, or its
    ``.ready`` folder while a swap is unfinished; None when there are none."""
    target = Path(target)
    ready = _beside(target, "ready")
    if ready.is_dir():
        return ready
    if target.is_dir():
        return target
    old = _beside(target, "old")
    return old if old.is_dir() else None


def is_results_folder(path: str | Path) -> bool:
    """Whether ``path`` holds a flycompile run's results: a ``summary.json`` naming its experiment."""
    p = Path(path) / SUMMARY
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and "experiment" in data


# ----------------------------------------------------------------------------- the lock


class FolderInUse(FlycompileError):
    """Another run holds the folder's lock."""


class FolderLock:
    """An exclusive lock on ``PARENT/.NAME.lock``, released by the OS when its holder dies (see the module doc)."""

    def __init__(self, target: str | Path, what: str = "run"):
        self.target = Path(target)
        self.path = lock_path(self.target)
        self.what = what
        self._fd: Optional[int] = None
        self.stale: Optional[dict] = None  # the holder recorded in a lock file left by a killed run

    def _info(self) -> dict:
        return {"pid": os.getpid(), "host": socket.gethostname(), "what": self.what,
                "started": datetime.datetime.now().astimezone().isoformat(timespec="seconds")}

    @staticmethod
    def _read(fd: int) -> Optional[dict]:
        try:
            os.lseek(fd, 0, os.SEEK_SET)
            data = os.read(fd, 4096)
            return json.loads(data.decode("utf-8")) if data.strip() else None
        except (OSError, ValueError):
            return None

    def _refuse(self, holder: Optional[dict], hint: str = "") -> FolderInUse:
        who = (f"{holder.get('what', 'a run')} (pid {holder.get('pid')} on {holder.get('host')}, started "
               f"{holder.get('started')})") if holder else "another run (its details are not written yet)"
        return FolderInUse(f"{self.target}: in use by {who}; lock {self.path}. Wait for it to finish, or write "
                           f"this run elsewhere (-o / --output){hint}")

    def acquire(self) -> "FolderLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(100):  # retried only when the file was replaced between open and lock
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                if fcntl is not None:
                    try:
                        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    except OSError as e:
                        if e.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                            raise self._refuse(self._read(fd)) from None
                        raise
                elif msvcrt is not None:  # pragma: no cover - Windows: lock one byte far past the text
                    os.lseek(fd, 1 << 30, os.SEEK_SET)
                    try:
                        msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
                    except OSError:
                        raise self._refuse(self._read(fd)) from None
                else:  # pragma: no cover - no OS lock: exclusive creation, a stale file must be removed by hand
                    os.close(fd)
                    fd = -1
                    try:
                        fd = os.open(self.path.with_suffix(".lock.x"), os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
                    except FileExistsError:
                        raise self._refuse(None, f" (no OS file lock here: if no run uses the folder, delete "
                                                 f"{self.path.with_suffix('.lock.x')})") from None
                # a releasing holder unlinks the file while still holding it: make sure ours is the one on disk
                try:
                    same = os.path.samestat(os.fstat(fd), os.stat(self.path))
                except FileNotFoundError:
                    same = False
                if not same and (fcntl is not None or msvcrt is not None):
                    os.close(fd)
                    continue
            except BaseException:
                if fd >= 0:
                    with contextlib.suppress(OSError):
                        os.close(fd)
                raise
            self.stale = self._read(fd)  # a released lock is removed: text here is a killed holder's
            os.lseek(fd, 0, os.SEEK_SET)
            os.ftruncate(fd, 0)
            os.write(fd, (json.dumps(self._info()) + "\n").encode("utf-8"))
            self._fd = fd
            return self
        raise FlycompileError(f"{self.path}: could not take the lock (the file kept being replaced)")  # pragma: no cover

    def release(self) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.path)  # while still held: the next run creates a fresh one
        if fcntl is None and msvcrt is None:  # pragma: no cover
            with contextlib.suppress(OSError):
                os.unlink(self.path.with_suffix(".lock.x"))
        with contextlib.suppress(OSError):
            os.close(self._fd)  # releases flock / msvcrt locks
        self._fd = None


# ----------------------------------------------------------------------------- checks, recovery


def check_target(target: str | Path, *, overwrite: bool = False) -> None:
    """Refuse a target that is a file, the current folder or one of its parents, the home folder, or (without
    ``overwrite``) a non-empty folder that is not a flycompile results folder."""
    target = Path(target)
    if target.exists() and not target.is_dir():
        raise FlycompileError(f"{target}: is a file, not a folder; the output (-o / --output) must be a folder "
                              "(a new one, or a results folder of an earlier run)")
    resolved = target.resolve()
    cwd = Path.cwd().resolve()
    if resolved == cwd or resolved in cwd.parents:
        raise FlycompileError(f"{target}: is the current folder{' ' if resolved == cwd else ' or one of its parents '}"
                              f"({cwd}); a run replaces its output folder as a whole, so it must be a folder of its "
                              "own: give -o a new folder name (e.g. -o results/myrun)")
    with contextlib.suppress(RuntimeError, KeyError):  # no home folder known
        if resolved == Path.home().resolve():
            raise FlycompileError(f"{target}: is the home folder; a run replaces its output folder as a whole: give "
                                  "-o a folder of its own (e.g. -o ~/results/myrun)")
    if resolved == Path(resolved.anchor):
        raise FlycompileError(f"{target}: is the filesystem root; give -o a folder of its own")
    if overwrite or not target.is_dir() or is_results_folder(target):
        return
    try:
        entries = sorted(p.name for p in target.iterdir())
    except OSError as e:
        raise FlycompileError(f"{target}: cannot list the folder: {e.strerror}") from None
    if entries:
        shown = ", ".join(entries[:5]) + (f", ... ({len(entries)} entries)" if len(entries) > 5 else "")
        raise FlycompileError(f"{target}: not empty and not a flycompile results folder (no {SUMMARY} of a run; it "
                              f"holds {shown}); a run replaces its output folder as a whole. Give -o a new folder, "
                              "or pass --overwrite to replace this one (its files are deleted when the run finishes)")


def check_inputs(target: str | Path, settings, *, what: str = "run", outputs: Iterable[str] = ()) -> None:
    """Refuse a setting naming an existing file or folder inside ``target``: the run replaces the folder as a
    whole, so an input read from it (e.g. ``imitate --evaluate`` of a checkpoint of the folder it writes into, a
    replay of a motion file of an earlier run's folder) would be deleted with the old results.  ``outputs``: the
    top-level settings that name a file the run writes (fit's ``fitted_spec``, written into the staging folder by
    :func:`into_staging`): the previous run's file there is not an input."""
    try:
        root = Path(target).resolve()
    except OSError:  # pragma: no cover
        return
    if not root.is_dir():
        return

    def walk(key, v):
        if isinstance(v, dict):
            for k, x in v.items():
                yield from walk(f"{key}.{k}" if key else str(k), x)
        elif isinstance(v, (list, tuple)):
            for x in v:
                yield from walk(key, x)
        elif isinstance(v, str) and v and len(v) < 4096:
            yield key, v

    skip = set(outputs)
    for key, v in walk("", settings):
        if key in skip:
            continue
        try:
            p = Path(v).expanduser()
            if not p.exists():
                continue
            p = p.resolve()
        except (OSError, ValueError):
            continue
        if p == root or root in p.parents:
            raise FlycompileError(f"{what}: setting '{key}' names {v}, inside the output folder {target}, which this "
                                  "run replaces when it finishes (the file would be deleted with the old results). "
                                  "Write this run elsewhere (-o / --output), or copy the file out first")


def _rmtree(path: Path) -> None:
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.exists():
        shutil.rmtree(path)


def recover(target: str | Path) -> None:
    """Finish a swap a killed run left unfinished (call with the lock held); see the module docstring."""
    target = Path(target)
    ready, old = _beside(target, "ready"), _beside(target, "old")
    if ready.is_dir():  # complete new results: finish putting them in place
        if target.exists():
            if old.exists():
                _rmtree(old)
            os.rename(target, old)
        os.rename(ready, target)
    if old.exists():
        if target.exists():
            _rmtree(old)  # the swap was done; only the deletion of the old results was left
        else:
            os.rename(old, target)  # not in the protocol (target and .ready both gone): keep what there is
    tmp = _beside(target, "partial.new")
    if tmp.exists():  # a staging folder killed while it was being filled from the resume files
        _rmtree(tmp)


def _link_copy(src: Path, dst: Path) -> None:
    """``src`` (file or folder) as hard links at ``dst``; a copy where hard links are not possible."""
    if src.is_dir():
        dst.mkdir(parents=True, exist_ok=True)
        for child in src.iterdir():
            _link_copy(child, dst / child.name)
        return
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _has_any(folder: Path, names: Iterable[str]) -> bool:
    for n in names:
        p = folder / n
        if p.is_file() or (p.is_dir() and any(q.is_file() for q in p.rglob("*"))):
            return True
    return False


# ----------------------------------------------------------------------------- the folder of one run


class ResultsFolder:
    """One run's hold on ``target``: write into :attr:`staging`, then :meth:`commit`.  Made by :func:`open_folder`."""

    def __init__(self, target: Path, staging: Path, lock: FolderLock, resume_files: tuple[str, ...]):
        self.target = target
        self.staging = staging
        self.lock = lock
        self.resume_files = resume_files
        self.committed = False
        self.seeded = False  # the staging folder started as hard links to the finished run's resume files

    def only_links(self) -> bool:
        """Whether every resume file in the staging folder is still the finished run's own file (a hard link of it):
        then the staging folder holds nothing the target does not, and a failed run can drop it."""
        for name in self.resume_files:
            base = self.staging / name
            if not base.exists():
                continue
            for f in ([base] if base.is_file() else [p for p in base.rglob("*") if p.is_file()]):
                twin = self.target / f.relative_to(self.staging)
                try:
                    if not os.path.samefile(f, twin):
                        return False
                except OSError:
                    return False
        return True

    def relocate_text(self, text: str) -> str:
        """``text`` (an error message) with staging paths named as the target's, for a staging folder seeded from
        the target: the file the user has, and the one to delete, is the target's."""
        if not self.seeded:
            return text
        for src, dst in ((str(self.staging.resolve()), str(self.target.resolve())), (str(self.staging), str(self.target))):
            text = text.replace(src + os.sep, dst + os.sep)
        return text

    def relocate(self, obj):
        """``obj`` (summary dict/list/str) with paths into the staging folder turned into paths into the target."""
        if isinstance(obj, dict):
            return {k: self.relocate(v) for k, v in obj.items()}
        if isinstance(obj, list):
            return [self.relocate(v) for v in obj]
        if isinstance(obj, tuple):
            return tuple(self.relocate(v) for v in obj)
        if isinstance(obj, str):
            for src, dst in ((str(self.staging), str(self.target)),
                             (str(self.staging.resolve()), str(self.target.resolve()))):
                if obj == src or obj.startswith(src + os.sep):
                    return dst + obj[len(src):]
        return obj

    def commit(self) -> None:
        """Put the finished staging folder in place of the target (the old results are deleted)."""
        ready, old = _beside(self.target, "ready"), _beside(self.target, "old")
        if ready.exists():
            _rmtree(ready)
        os.rename(self.staging, ready)  # from here the new results are known complete (recover() finishes)
        if self.target.exists():
            if old.exists():
                _rmtree(old)
            os.rename(self.target, old)
        os.rename(ready, self.target)
        self.committed = True
        if old.exists():
            _rmtree(old)


def _made_parents(path: Path) -> list[Path]:
    """The missing ancestors of ``path``, deepest first (removed again when a run fails and they stay empty)."""
    out = []
    p = path.parent
    while not p.exists() and p != p.parent:
        out.append(p)
        p = p.parent
    return out


@contextlib.contextmanager
def open_folder(target: str | Path, *, what: str = "run", resume: bool = False, resume_files: Iterable[str] = (),
                overwrite: bool = False) -> Iterator[ResultsFolder]:
    """Hold ``target`` for one run: checks, lock, recovery, a staging folder (see the module docstring).

    The caller writes into ``folder.staging`` and calls ``folder.commit()`` when the run has finished.  On leaving
    the block without a commit (an error, a kill), the staging folder is kept if it holds resume files and removed
    otherwise, and folders this call created are removed again if they are empty.
    """
    target = Path(target)
    resume_files = tuple(resume_files)
    check_target(target, overwrite=True)  # file / cwd / home: before anything is created
    parents = _made_parents(target)
    lock = FolderLock(target, what)
    try:
        lock.acquire()
    except BaseException:
        _remove_empty(parents)
        raise
    folder = None
    try:
        if lock.stale:
            s = lock.stale
            print(f"note: {target}: taking over the lock of a run that ended without releasing it ({s.get('what')}, "
                  f"pid {s.get('pid')} on {s.get('host')}, started {s.get('started')})", file=sys.stderr)
        recover(target)
        staging = staging_path(target)
        keep = resume and staging.is_dir() and _has_any(staging, resume_files)
        src = committed(target)
        # a legacy or resumable folder holding the experiment's resume files is this experiment's own folder
        ours_for_resume = resume and src is not None and _has_any(src, resume_files)
        if not ours_for_resume:
            check_target(target, overwrite=overwrite)
        if keep:  # continue where the killed run stopped: only its resume files
            for child in list(staging.iterdir()):
                if child.name not in resume_files:
                    _rmtree(child)
        else:
            if staging.exists():
                _rmtree(staging)  # a stale staging folder of a run that is not resumed
            tmp = _beside(target, "partial.new")
            tmp.mkdir()
            if resume and src is not None:
                for name in resume_files:
                    if (src / name).exists():
                        _link_copy(src / name, tmp / name)
            os.rename(tmp, staging)  # filled completely or not at all
        folder = ResultsFolder(target, staging, lock, resume_files)
        folder.seeded = not keep and resume and src is not None and _has_any(staging, resume_files)
        yield folder
    finally:
        try:
            if folder is not None and not folder.committed:
                st = folder.staging
                if st.exists() and (not _has_any(st, resume_files) or (folder.seeded and folder.only_links())):
                    _rmtree(st)  # nothing to resume from that the target does not hold itself
        finally:
            lock.release()
            with contextlib.suppress(OSError):
                if not target.exists() and not any(target.parent.glob(f".{glob.escape(target.name)}.*")):
                    _remove_empty(parents)


def _remove_empty(folders: list[Path]) -> None:
    for p in folders:
        try:
            p.rmdir()
        except OSError:
            return
