"""Demonstration datasets in ManiSkill's trajectory layout (``traj_<i>`` groups, JSON sidecar; not
robomimic's ``data/demo_<k>``), written crash-safely.

Layout
------
A dataset is one HDF5 file ``<name>.h5`` and a JSON sidecar ``<name>.json`` beside it (ManiSkill's
``trajectory.h5`` + ``trajectory.json``)::

    <name>.h5
      attrs: format = "resbench.demos/1"
      traj_<i>/                       one group per episode, i = 0, 1, ...
        obs         (T+1, obs_dim) float32   observations o_0 .. o_T
        actions     (T, act_dim)   float32   a_t taken in o_t
        rewards     (T,)           float32   r_t after a_t
        terminated  (T,)           bool      gymnasium's flags after a_t
        truncated   (T,)           bool
        wrist       (T+1, 3)       float32   wrist position, world frame, metres
        attrs: seed (int), success (bool), return (float), strategy (str), noise (float),
               length (int = T)

    <name>.json
      {"format": "resbench.demos/1",
       "env_info": {...},          # the caller's: task id, backend, task spec, max_episode_steps,
                                   # control and physics rates
       "collector": {...},         # the caller's: teacher, noise, code identity, ...
       "obs_dim": int | null, "act_dim": int | null,
       "episodes": [{"episode_id", "seed", "success", "return", "strategy", "length", "noise"},
                    ...]}

The sidecar is the dataset's table of contents: ``episodes[i]`` describes group ``traj_<i>``,
and ``load_dataset`` refuses a pair whose groups and sidecar disagree.

Crash safety and resume
-----------------------
HDF5 has no journal: a file killed while open for writing may be left unreadable, and SWMR mode
(the one consistent-under-writes mode) cannot create groups. So nothing is ever modified in
place. While a collection runs, its state is a directory ``<name>.h5.partial/``:

- ``shard_<j>.h5``: ``commit_every`` consecutive episodes, each shard written whole to a temp
  file, fsynced and renamed (``_atomic_h5``), never touched again;
- ``index.json``: the partial sidecar (the layout above plus ``"shards": [{"file", "episodes"}]``),
  rewritten atomically (``resbench.core.atomic.atomic_write``) *after* each new shard is durable.

Invariant: **the (partial or final) sidecar lists exactly the complete episodes.** Every episode
the index lists lies in a shard that was fsynced before the index named it; a shard the index
does not name (a kill between the shard's rename and the index's) and temp files are deleted when
the directory is reopened, and their episodes are collected again. A kill therefore loses at most
the ``commit_every`` episodes still in memory, never an earlier one.

``close()`` commits what is pending, then merges: it copies every shard's groups into a temp
file beside ``<name>.h5``, fsyncs it and renames it over ``<name>.h5``, writes ``<name>.json``
atomically, and only then removes ``<name>.h5.partial/`` (its ``index.json`` first). While that
index exists it is the authority: a kill before the sidecar is written leaves it intact, and
reopening the writer resumes from it (a half-finished close is simply redone); a kill after leaves
a finished pair and an index-less directory, which the next writer deletes as garbage.

``DatasetWriter(path, env_info, collector)`` thus resumes in three cases: a ``.partial``
directory exists (continue after its last listed episode), a finished dataset exists (its file
becomes shard 0 of a new ``.partial`` and collection continues after its last episode), or
nothing exists (start at episode 0). ``writer.n_done`` tells the caller where it stands. The
``env_info`` and ``collector`` must equal the stored ones (compared as canonical JSON); otherwise
the writer raises ``DatasetError`` and touches nothing. One writer per dataset at a time: there
is no lock.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import h5py
import numpy as np

from resbench.core.atomic import atomic_path, atomic_write, fsync_path

FORMAT = "resbench.demos/1"
"""``format`` of the HDF5 file's root attrs, the sidecar and the partial index."""
EPISODE_KEYS = ("episode_id", "seed", "success", "return", "strategy", "length", "noise")
"""Keys of one entry of the sidecar's ``episodes``."""
INDEX_NAME = "index.json"
"""The partial sidecar inside ``<name>.h5.partial/``."""


class DatasetError(ValueError):
    """A dataset file is missing, damaged, or belongs to another collection."""


def sidecar_path(path: Path | str) -> Path:
    """``<name>.json`` beside ``<name>.h5`` (ManiSkill's ``trajectory.json``)."""
    return Path(path).with_suffix(".json")


def partial_dir(path: Path | str) -> Path:
    """``<name>.h5.partial/``: the state of an unfinished collection (module docstring)."""
    path = Path(path)
    return path.with_name(path.name + ".partial")


def _canonical(obj: Any) -> str:
    # Same definition as resbench.results.hashing.canonical_json (tasks import nothing above).
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


# ----------------------------------------------------------------------------- one episode
def _array(name: str, value: Any, dtype: type, ndim: int) -> np.ndarray:
    arr = np.asarray(value)
    if dtype is np.bool_:
        if arr.dtype != np.bool_:
            if not (np.issubdtype(arr.dtype, np.integer) and np.isin(arr, (0, 1)).all()):
                raise ValueError(f"{name} must hold booleans (or 0/1), got dtype {arr.dtype}")
            arr = arr.astype(np.bool_)
    else:
        if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
            raise ValueError(f"{name} must be numeric, got dtype {arr.dtype}")
        arr = arr.astype(dtype)
        if not np.isfinite(arr).all():
            bad = np.argwhere(~np.isfinite(arr))[0].tolist()
            raise ValueError(f"{name} holds a non-finite value at index {bad} (a diverged "
                             f"simulation?); do not store this episode")
    if arr.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-D, got shape {arr.shape}")
    return np.ascontiguousarray(arr)


@dataclass(frozen=True, eq=False)
class EpisodeData:
    """One demonstration episode of T policy steps. Arrays are converted to the stored dtypes
    and checked on construction; a shape that does not fit raises ``ValueError``."""

    obs: np.ndarray
    """(T+1, obs_dim) float32: observations o_0 (after reset) .. o_T (after the last action)."""
    actions: np.ndarray
    """(T, act_dim) float32: a_t, taken in o_t (the executed action: with noise, if any)."""
    teacher_actions: np.ndarray
    """(T, act_dim) float32: the teacher's noise-free action in o_t (equal to ``actions`` at
    noise 0): labels that correct the states the noise led to (DART-style imitation)."""
    rewards: np.ndarray
    """(T,) float32: r_t, received after a_t."""
    terminated: np.ndarray
    """(T,) bool: gymnasium's ``terminated`` after a_t (only the last step may be True)."""
    truncated: np.ndarray
    """(T,) bool: gymnasium's ``truncated`` after a_t (only the last step may be True)."""
    wrist: np.ndarray
    """(T+1, 3) float32: wrist position at o_0 .. o_T, world frame, metres."""
    seed: int
    """Seed of ``env.reset`` (fixes the start state)."""
    success: bool
    """The task's success at the episode's last step."""
    strategy: str
    """Name of the teacher's strategy (mode) this episode followed."""
    noise: float
    """The teacher's noise level for this episode (its own units, ≥ 0)."""

    def __post_init__(self) -> None:
        obs = _array("obs", self.obs, np.float32, 2)
        actions = _array("actions", self.actions, np.float32, 2)
        T = actions.shape[0]
        if T < 1:
            raise ValueError("an episode needs at least one action (actions has 0 rows)")
        if obs.shape[0] != T + 1:
            raise ValueError(f"obs must have one row more than actions (o_0 .. o_T for T = {T} "
                             f"actions), got obs {obs.shape} and actions {actions.shape}")
        if obs.shape[1] < 1 or actions.shape[1] < 1:
            raise ValueError(f"obs and actions need at least one column, got {obs.shape} and "
                             f"{actions.shape}")
        teacher = _array("teacher_actions", self.teacher_actions, np.float32, 2)
        if teacher.shape != actions.shape:
            raise ValueError(f"teacher_actions must have the shape of actions {actions.shape}, "
                             f"got {teacher.shape}")
        arrays = {"obs": obs, "actions": actions, "teacher_actions": teacher}
        for name, dtype in (("rewards", np.float32), ("terminated", np.bool_),
                            ("truncated", np.bool_)):
            arr = _array(name, getattr(self, name), dtype, 1)
            if arr.shape != (T,):
                raise ValueError(f"{name} must have shape ({T},) (one per action), got "
                                 f"{arr.shape}")
            arrays[name] = arr
        done = arrays["terminated"] | arrays["truncated"]
        if done[:-1].any():
            t = int(np.argmax(done[:-1]))
            raise ValueError(f"the episode ends at step {t} (terminated/truncated) but has "
                             f"{T} actions; cut it after its first done step")
        wrist = _array("wrist", self.wrist, np.float32, 2)
        if wrist.shape != (T + 1, 3):
            raise ValueError(f"wrist must have shape ({T + 1}, 3) (one position per "
                             f"observation), got {wrist.shape}")
        arrays["wrist"] = wrist
        for name, arr in arrays.items():
            object.__setattr__(self, name, arr)
        if isinstance(self.seed, (bool, np.bool_)) or not isinstance(self.seed, (int, np.integer)):
            raise ValueError(f"seed must be an integer, got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))
        if not isinstance(self.success, (bool, np.bool_)):
            raise ValueError(f"success must be a bool, got {self.success!r}")
        object.__setattr__(self, "success", bool(self.success))
        if not isinstance(self.strategy, str):
            raise ValueError(f"strategy must be a string, got {self.strategy!r}")
        if isinstance(self.noise, bool) or not isinstance(self.noise, (int, float, np.number)) \
                or not math.isfinite(self.noise) or self.noise < 0:
            raise ValueError(f"noise must be a finite number ≥ 0, got {self.noise!r}")
        object.__setattr__(self, "noise", float(self.noise))

    @property
    def length(self) -> int:
        """T, the number of policy steps."""
        return int(self.actions.shape[0])

    @property
    def ret(self) -> float:
        """Undiscounted return Σ_t r_t (summed in float64)."""
        return float(self.rewards.astype(np.float64).sum())

    def metadata(self, episode_id: int) -> dict:
        """The sidecar entry of this episode as episode ``episode_id``."""
        return {"episode_id": int(episode_id), "seed": self.seed, "success": self.success,
                "return": self.ret, "strategy": self.strategy, "length": self.length,
                "noise": self.noise}


_ARRAYS = ("obs", "actions", "teacher_actions", "rewards", "terminated", "truncated", "wrist")


def _write_episode(f: h5py.File, episode_id: int, ep: EpisodeData) -> None:
    g = f.create_group(f"traj_{episode_id}")
    for name in _ARRAYS:
        g.create_dataset(name, data=getattr(ep, name))
    meta = ep.metadata(episode_id)
    for key in ("seed", "success", "return", "strategy", "length", "noise"):
        g.attrs[key] = meta[key]


def _read_episode(g: h5py.Group) -> EpisodeData:
    a = g.attrs
    return EpisodeData(**{name: g[name][()] for name in _ARRAYS}, seed=int(a["seed"]),
                       success=bool(a["success"]), strategy=str(a["strategy"]),
                       noise=float(a["noise"]))


# ----------------------------------------------------------------------------- files
@contextlib.contextmanager
def _atomic_h5(path: Path) -> Iterator[h5py.File]:
    """An HDF5 file written on a temp file beside ``path`` and renamed over it when complete
    (``resbench.core.atomic.atomic_path``)."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = FORMAT
        yield f


def _write_json(path: Path, obj: dict) -> None:
    with atomic_write(path) as f:
        json.dump(obj, f, indent=1, sort_keys=True, allow_nan=False)
        f.write("\n")


def _read_json(path: Path, what: str) -> dict:
    try:
        obj = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: no {what}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DatasetError(f"{path}: unreadable {what} ({e})") from None
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise DatasetError(f"{path}: not a {FORMAT} {what} (format "
                           f"{obj.get('format') if isinstance(obj, dict) else None!r})")
    missing = {"env_info", "collector", "obs_dim", "act_dim", "episodes"} - set(obj)
    if missing:
        raise DatasetError(f"{path}: {what} lacks {sorted(missing)}")
    for i, e in enumerate(obj["episodes"]):
        if not isinstance(e, dict) or set(e) != set(EPISODE_KEYS) or e["episode_id"] != i:
            raise DatasetError(f"{path}: episode entry {i} is not {{{', '.join(EPISODE_KEYS)}}} "
                               f"with episode_id {i}: {e!r}")
    return obj


def _json_dict(name: str, value: Any) -> dict:
    if not isinstance(value, dict):
        raise TypeError(f"{name} must be a dict, got {type(value).__name__}")
    try:
        return json.loads(_canonical(value))
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be JSON-serialisable with finite numbers ({e})") from None


# ----------------------------------------------------------------------------- writer
class DatasetWriter:
    """Collects episodes into ``path`` (``<name>.h5``) crash-safely and resumably (module
    docstring). Use as a context manager: a clean exit ``close()``s (merges into the final
    file); an exception commits the complete episodes and leaves the ``.partial`` directory, so
    the same ``DatasetWriter(path, env_info, collector)`` resumes it."""

    def __init__(self, path: Path | str, env_info: dict, collector: dict, commit_every: int = 1):
        """``env_info``/``collector``: JSON-ready dicts stored in the sidecar (and compared on
        resume); ``commit_every``: episodes per durable shard (a kill loses at most that many).
        Raises ``DatasetError`` if a dataset or partial collection at ``path`` was made with
        another ``env_info``/``collector``."""
        if isinstance(commit_every, bool) or not isinstance(commit_every, int) \
                or commit_every < 1:
            raise ValueError(f"commit_every must be an integer ≥ 1, got {commit_every!r}")
        self.path = Path(path)
        self.commit_every = commit_every
        self.env_info = _json_dict("env_info", env_info)
        self.collector = _json_dict("collector", collector)
        self._dir = partial_dir(self.path)
        self._pending: list[EpisodeData] = []
        self._closed = False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if (self._dir / INDEX_NAME).exists():
            self._index = _read_json(self._dir / INDEX_NAME, "partial index")
            self._check_identity(self._index, self._dir / INDEX_NAME)
            self._drop_unlisted()
        else:
            self._index = None
            if self.path.exists() or sidecar_path(self.path).exists():
                try:
                    final = load_dataset(self.path)  # validates the pair
                except DatasetError as e:
                    raise DatasetError(f"{e} — not resuming it, and not overwriting it") \
                        from None
                self._check_identity(final._meta, sidecar_path(self.path))
                self._index = dict(final._meta, shards=[])
            if self._dir.exists():  # a directory without index: nothing committed there
                shutil.rmtree(self._dir)
            self._dir.mkdir()
            if self._index is None:
                self._index = {"format": FORMAT, "env_info": self.env_info,
                               "collector": self.collector, "obs_dim": None, "act_dim": None,
                               "episodes": [], "shards": []}
            elif self._index["episodes"]:
                shard = self._dir / "shard_00000.h5"
                _atomic_copy(self.path, shard)
                self._index["shards"] = [{"file": shard.name, "episodes": list(
                    range(len(self._index["episodes"])))}]
            _write_json(self._dir / INDEX_NAME, self._index)

    def _check_identity(self, stored: dict, where: Path) -> None:
        for key in ("env_info", "collector"):
            if _canonical(stored[key]) != _canonical(getattr(self, key)):
                diff = _first_difference(stored[key], getattr(self, key))
                raise DatasetError(f"{where} was collected with another {key} ({diff}); pass "
                                   f"the same {key} to resume it, or write to another path "
                                   f"(nothing was changed)")

    def _drop_unlisted(self) -> None:
        listed = {s["file"] for s in self._index["shards"]} | {INDEX_NAME}
        for s in self._index["shards"]:
            if not (self._dir / s["file"]).is_file():
                raise DatasetError(f"{self._dir}: {INDEX_NAME} lists {s['file']}, which is "
                                   f"missing (was the directory edited?); the listed episodes "
                                   f"cannot be recovered")
        for p in self._dir.iterdir():
            if p.name in listed:
                continue
            if p.is_dir():
                shutil.rmtree(p)
            else:
                p.unlink()

    @property
    def n_done(self) -> int:
        """Episodes in the dataset so far (committed and pending): the id of the next one."""
        return len(self._index["episodes"]) + len(self._pending)

    @property
    def episodes(self) -> list[dict]:
        """Sidecar entries of the committed episodes (e.g. to see which seeds are done)."""
        return [dict(e) for e in self._index["episodes"]]

    def append(self, ep: EpisodeData) -> int:
        """Add ``ep`` as the next episode; its id. Commits every ``commit_every`` episodes."""
        if self._closed:
            raise DatasetError(f"the writer of {self.path} is closed")
        if not isinstance(ep, EpisodeData):
            raise TypeError(f"append takes an EpisodeData, got {type(ep).__name__}")
        dims = (ep.obs.shape[1], ep.actions.shape[1])
        known = (self._index["obs_dim"], self._index["act_dim"])
        if self._pending:
            known = (self._pending[0].obs.shape[1], self._pending[0].actions.shape[1])
        if known != (None, None) and dims != known:
            raise ValueError(f"episode {self.n_done} has obs/action dims {dims}, the dataset "
                             f"has {known}")
        self._pending.append(ep)
        if len(self._pending) >= self.commit_every:
            self.flush()
        return self.n_done - 1

    def flush(self) -> None:
        """Commit the pending episodes: one new durable shard, then the index naming it."""
        if not self._pending:
            return
        first = len(self._index["episodes"])
        ids = list(range(first, first + len(self._pending)))
        shard = self._dir / f"shard_{len(self._index['shards']):05d}.h5"
        with _atomic_h5(shard) as f:
            for i, ep in zip(ids, self._pending):
                _write_episode(f, i, ep)
        index = dict(self._index)
        index["episodes"] = self._index["episodes"] + [
            ep.metadata(i) for i, ep in zip(ids, self._pending)]
        index["shards"] = self._index["shards"] + [{"file": shard.name, "episodes": ids}]
        index["obs_dim"] = int(self._pending[0].obs.shape[1])
        index["act_dim"] = int(self._pending[0].actions.shape[1])
        _write_json(self._dir / INDEX_NAME, index)
        self._index = index
        self._pending = []

    def close(self) -> Path:
        """Commit, merge the shards into ``path``, write its sidecar, remove the ``.partial``
        directory (in that order: module docstring). Returns ``path``."""
        if self._closed:
            return self.path
        self.flush()
        with _atomic_h5(self.path) as dst:
            for s in self._index["shards"]:
                with h5py.File(self._dir / s["file"], "r") as src:
                    for i in s["episodes"]:
                        src.copy(src[f"traj_{i}"], dst, name=f"traj_{i}")
        final = {k: v for k, v in self._index.items() if k != "shards"}
        _write_json(sidecar_path(self.path), final)
        # the index goes first: a directory without one holds nothing committed (a kill during
        # the removal leaves garbage that the next writer deletes, never a half-listed index)
        (self._dir / INDEX_NAME).unlink()
        fsync_path(self._dir)
        shutil.rmtree(self._dir)
        fsync_path(self.path.parent)
        self._closed = True
        return self.path

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:  # keep what is complete; the .partial directory stays for a resume
            with contextlib.suppress(Exception):
                self.flush()
            self._closed = True


def _atomic_copy(src: Path, dst: Path) -> None:
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)


def _first_difference(old: Any, new: Any, path: str = "") -> str:
    if isinstance(old, dict) and isinstance(new, dict):
        for k in sorted(set(old) | set(new)):
            if _canonical(old.get(k)) != _canonical(new.get(k)):
                return _first_difference(old.get(k), new.get(k), f"{path}.{k}" if path else k)
    return f"{path or 'value'}: stored {json.dumps(old)}, given {json.dumps(new)}"


# ----------------------------------------------------------------------------- reader
class Dataset:
    """A finished dataset (``load_dataset``). Episodes are read from the HDF5 file on demand."""

    def __init__(self, path: Path, meta: dict):
        self.path = path
        self._meta = meta

    @property
    def env_info(self) -> dict:
        """The env description the collector stored (task id, backend, spec, rates, ...)."""
        return json.loads(_canonical(self._meta["env_info"]))

    @property
    def collector(self) -> dict:
        """What the collector stored about itself (teacher, noise, code identity, ...)."""
        return json.loads(_canonical(self._meta["collector"]))

    @property
    def episodes(self) -> list[dict]:
        """The sidecar's episode entries (``EPISODE_KEYS``), in id order."""
        return [dict(e) for e in self._meta["episodes"]]

    @property
    def obs_dim(self) -> int | None:
        return self._meta["obs_dim"]

    @property
    def act_dim(self) -> int | None:
        return self._meta["act_dim"]

    @property
    def id(self) -> str:
        """``dataset_id`` of this dataset."""
        return _dataset_id(self._meta)

    def __len__(self) -> int:
        return len(self._meta["episodes"])

    def _ids(self, ids: Sequence[int]) -> list[int]:
        out = [int(i) for i in ids]
        if not out:
            raise ValueError("no episode ids given")
        bad = [i for i in out if not 0 <= i < len(self)]
        if bad:
            raise ValueError(f"episode ids {bad[:5]} out of range: the dataset has {len(self)} "
                             f"episodes (0 .. {len(self) - 1})")
        if len(set(out)) != len(out):
            raise ValueError("episode ids repeat; pass each episode once")
        return out

    def _read(self, ids: Sequence[int], fn: Callable[[EpisodeData], Any]) -> list:
        out = []
        with h5py.File(self.path, "r") as f:
            for i in self._ids(ids):
                ep = _read_episode(f[f"traj_{i}"])
                meta = self._meta["episodes"][i]
                if (ep.seed, ep.success, ep.length) != (meta["seed"], meta["success"],
                                                        meta["length"]):
                    raise DatasetError(f"{self.path}: traj_{i} (seed {ep.seed}, length "
                                       f"{ep.length}) does not match its sidecar entry {meta}")
                out.append(fn(ep))
        return out

    def episode(self, i: int) -> EpisodeData:
        """Episode ``i`` with its arrays."""
        return self._read([i], lambda ep: ep)[0]

    def transitions(self, ids: Sequence[int], labels: str = "executed"
                    ) -> tuple[np.ndarray, np.ndarray]:
        """``(obs, actions)``: the pairs (o_t, a_t), t < T, of episodes ``ids`` in that order,
        shapes (N, obs_dim) and (N, act_dim), N = Σ T_i (each episode's last obs has no
        action and is left out). ``labels``: ``"executed"`` (the actions taken, noise included)
        or ``"teacher"`` (the teacher's noise-free actions in the same states)."""
        if labels not in ("executed", "teacher"):
            raise ValueError(f"labels must be 'executed' or 'teacher', got {labels!r}")
        pick = (lambda ep: ep.actions) if labels == "executed" else \
            (lambda ep: ep.teacher_actions)
        pairs = self._read(ids, lambda ep: (ep.obs[:-1], pick(ep)))
        return (np.concatenate([o for o, _ in pairs]), np.concatenate([a for _, a in pairs]))

    def episode_actions(self, ids: Sequence[int]) -> list[np.ndarray]:
        """The executed actions (T_i, act_dim) of each episode of ``ids``, in that order."""
        return self._read(ids, lambda ep: ep.actions)

    def transition_episode_ids(self, ids: Sequence[int]) -> np.ndarray:
        """(N,) int64: the episode id of each row of ``transitions(ids)`` (from the sidecar)."""
        ids = self._ids(ids)
        return np.concatenate([np.full(self._meta["episodes"][i]["length"], i, dtype=np.int64)
                               for i in ids])

    def wrist_points(self, ids: Sequence[int]) -> np.ndarray:
        """(M, 3) float32: every wrist position (all T_i + 1 of each) of episodes ``ids``,
        world frame, metres; M = Σ (T_i + 1)."""
        return np.concatenate(self._read(ids, lambda ep: ep.wrist))


def load_dataset(path: Path | str) -> Dataset:
    """Open the finished dataset ``path`` (``<name>.h5`` with ``<name>.json``); ``DatasetError``
    if a file is missing or the two disagree."""
    path = Path(path)
    if not path.exists():
        hint = (f"; an unfinished collection is in {partial_dir(path)}: reopen it with "
                f"DatasetWriter and close() it" if partial_dir(path).exists() else "")
        raise DatasetError(f"{path}: no such dataset{hint}")
    meta = _read_json(sidecar_path(path), "dataset sidecar")
    try:
        with h5py.File(path, "r") as f:
            groups = set(f.keys())
            fmt = f.attrs.get("format")
    except OSError as e:
        raise DatasetError(f"{path}: unreadable HDF5 file ({e})") from None
    if fmt != FORMAT:
        raise DatasetError(f"{path}: not a {FORMAT} file (format {fmt!r})")
    expected = {f"traj_{i}" for i in range(len(meta["episodes"]))}
    if groups != expected:
        extra, missing = sorted(groups - expected), sorted(expected - groups)
        raise DatasetError(f"{path} and {sidecar_path(path).name} disagree (groups not listed: "
                           f"{extra[:5]}, listed but missing: {missing[:5]}); if a collection "
                           f"was interrupted while closing, reopen it with DatasetWriter and "
                           f"close() it")
    return Dataset(path, meta)


def _dataset_id(meta: dict) -> str:
    blob = _canonical({"env_info": meta["env_info"], "episodes": meta["episodes"]})
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def dataset_id(path: Path | str) -> str:
    """16 hex digits of the SHA-256 of the sidecar's ``env_info`` and ``episodes`` (canonical
    JSON): the name records give the dataset. (The arrays are not hashed; the episode entries —
    seeds, returns, lengths — and the env identify a collection.)"""
    return _dataset_id(_read_json(sidecar_path(path), "dataset sidecar"))
