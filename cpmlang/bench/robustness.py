"""The robustness probe suite: generated bad inputs, faults and kills, each tried as a user would.

A :class:`Probe` writes its inputs into a fresh folder and runs one ``python -m cpmlang ...``
command there, as its own process under a memory cap (``RLIMIT_AS``, :data:`MEMORY_LIMIT`) and
a time limit. Its outcome is one of:

* ``clear error`` (or ``ok`` for a probe that must succeed): the exit status is one the probe
  expects (1 user error, 2 usage error, 130 / 143 / 141 for SIGINT / SIGTERM / a closed pipe), the
  message matches, and nothing says ``Traceback``;
* ``traceback``: a Python traceback reached the user;
* ``hang``: the command ran past its time limit;
* ``crash``: any other exit (the memory cap, a signal, an unexpected status);
* ``data lost``: a file the probe protects changed or vanished.

The probe classes are those of the reliability issue: skill files, scene files, trajectory files,
weights, raw clouds, command-line arguments, signals and concurrent writers. ``cpmlang bench
robustness`` runs them all and writes ``results/robustness.md``; ``tests/robustness`` runs the
same probes and fails on any outcome that is not the expected one.

Length (~1160 lines, over the project's ~300): the probe catalogue: 237 probes in groups (skills,
scenes, trajectories, weights, clouds, signals, writers), each group a function beside the input
builders only it uses, and the runner that starts each probe in its own process. It is one table
of what cpmlang promises on bad input; split by group, that table would be scattered over files
that share the runner and builders.
"""

from __future__ import annotations

import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

MEMORY_LIMIT = 4 << 30
"""Bytes of address space each probe's process may map (the issue's 4 GB)."""

TIME_LIMIT = 90.0
"""Seconds a probe's command may run before it counts as a hang."""

OUTCOMES = ("ok", "clear error", "traceback", "hang", "crash", "data lost")


@dataclass(frozen=True)
class Probe:
    """One bad input (or fault) and what a user must see.

    Attributes:
        name: ``class/what``, e.g. ``scene/nan-points``.
        setup: writes the inputs into the folder it is given and returns the ``cpmlang`` arguments.
        exit_codes: the acceptable exit statuses (``(0,)`` for a probe that must succeed).
        message: a regular expression the output (stderr, then stdout) must match.
        protect: files (relative to the folder) that must be byte-identical afterwards.
        absent: files that must not exist afterwards (what a malicious input tried to create).
        env: extra environment variables; ``{folder}`` in a value is replaced by the folder.
        run: a custom runner ``(probe, folder) -> (status, output)`` for signals, pipes and
            concurrent writers; default: run the command and wait.
        time_limit: seconds.
    """

    name: str
    setup: Callable[[Path], list[str]]
    exit_codes: tuple[int, ...] = (1,)
    message: str | None = None
    protect: tuple[str, ...] = ()
    absent: tuple[str, ...] = ()
    env: dict = field(default_factory=dict)
    run: Callable | None = None
    time_limit: float = TIME_LIMIT

    @property
    def kind(self) -> str:
        return self.name.split("/", 1)[0]


@dataclass
class ProbeResult:
    name: str
    outcome: str
    status: int | None
    seconds: float
    detail: str = ""

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "outcome": self.outcome,
            "status": self.status,
            "seconds": round(self.seconds, 2),
            "detail": self.detail,
        }


# --- running --------------------------------------------------------------------------------------


def _limit_memory() -> None:  # runs in the child, before exec
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def _environment(probe: Probe, folder: Path) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore", "CPMLANG_HOME": str(folder / ".cpmlang-home")}
    env.pop("CPMLANG_PRIMITIVES", None)
    env.update({k: v.replace("{folder}", str(folder)) for k, v in probe.env.items()})
    return env


def command(args: list[str]) -> list[str]:
    """The process a probe runs: this interpreter's ``python -m cpmlang ARGS``."""
    return [sys.executable, "-m", "cpmlang", *args]


def _run_and_wait(probe: Probe, folder: Path, args: list[str]) -> tuple[int | None, str]:
    try:
        done = subprocess.run(
            command(args),
            cwd=folder,
            env=_environment(probe, folder),
            capture_output=True,
            timeout=probe.time_limit,
            preexec_fn=_limit_memory,
            stdin=subprocess.DEVNULL,
        )
    except subprocess.TimeoutExpired as expired:
        return None, _text(expired.stderr) + _text(expired.stdout)
    return done.returncode, _text(done.stderr) + "\n" + _text(done.stdout)


def _text(data) -> str:
    if data is None:
        return ""
    return data.decode("utf-8", "replace") if isinstance(data, bytes) else data


def _digest(path: Path) -> bytes | None:
    return path.read_bytes() if path.is_file() else None


def run_probe(probe: Probe, root: Path) -> ProbeResult:
    """Set the probe up in a fresh folder under ``root``, run it and judge the outcome."""
    folder = Path(tempfile.mkdtemp(prefix=re.sub(r"\W", "_", probe.name) + "-", dir=root))
    start = time.perf_counter()
    try:
        args = probe.setup(folder)
        before = {name: _digest(folder / name) for name in probe.protect}
        status, output = (probe.run or _run_and_wait)(probe, folder, args)
    except Exception as error:  # noqa: BLE001 - a broken probe is reported, not raised
        return ProbeResult(
            probe.name, "crash", None, time.perf_counter() - start, f"probe setup failed: {type(error).__name__}: {error}"
        )
    seconds = time.perf_counter() - start
    tail = output.strip()[-600:]
    if status is None:
        return ProbeResult(probe.name, "hang", None, seconds, f"over {probe.time_limit:.0f} s")
    if "Traceback (most recent call last)" in output:
        return ProbeResult(probe.name, "traceback", status, seconds, tail)
    lost = [name for name, data in before.items() if data is not None and _digest(folder / name) != data]
    if lost:
        return ProbeResult(probe.name, "data lost", status, seconds, f"changed: {', '.join(lost)}")
    created = [name for name in probe.absent if (folder / name).exists()]
    if created:
        return ProbeResult(probe.name, "crash", status, seconds, f"the input ran code: it created {', '.join(created)}")
    if status not in probe.exit_codes:
        return ProbeResult(probe.name, "crash", status, seconds, f"exit {status}, expected {probe.exit_codes}: {tail}")
    if probe.message and not re.search(probe.message, output):
        return ProbeResult(probe.name, "crash", status, seconds, f"message not matching /{probe.message}/: {tail}")
    outcome = "ok" if probe.exit_codes == (0,) else "clear error"
    shutil.rmtree(folder, ignore_errors=True)
    return ProbeResult(probe.name, outcome, status, seconds, tail.splitlines()[0] if tail else "")


def run_probes(probes: list[Probe], root: str | Path | None = None, workers: int = 2, progress=None) -> list[ProbeResult]:
    """Run every probe (``workers`` at once), in the order given."""
    root = Path(root or tempfile.mkdtemp(prefix="cpmlang-probes-"))
    root.mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor(workers) as pool:
        results = []
        for result in pool.map(lambda p: run_probe(p, root), probes):
            results.append(result)
            if progress:
                progress(result)
    return results


# --- inputs ---------------------------------------------------------------------------------------


def _skill(name: str = "pour") -> Path:
    from cpmlang.paths import skills_dir

    return skills_dir() / f"{name}.cpm"


_SCENE_CACHE: dict[str, dict] = {}


def _scene_arrays(function: str = "mug", anchor: str = "bowl") -> dict:
    """A valid procedural scene's arrays (made once per process)."""
    key = f"{function}-{anchor}"
    if key not in _SCENE_CACHE:
        from cpmlang.scene import save_scene
        from cpmlang.sim import make_scene

        with tempfile.TemporaryDirectory() as tmp:
            save_scene(make_scene(function, anchor, 0), Path(tmp) / "s.npz")
            with np.load(Path(tmp) / "s.npz", allow_pickle=False) as archive:
                _SCENE_CACHE[key] = {k: archive[k] for k in archive.files}
    return {k: v.copy() for k, v in _SCENE_CACHE[key].items()}


def _write_npz(path: Path, arrays: dict) -> None:
    np.savez(path, **arrays)


def _valid_trajectory(folder: Path) -> dict:
    """A trajectory document for the standard scene: identity poses, as `cpmlang run` writes them."""
    from cpmlang import __version__

    eye = np.eye(4).tolist()
    return {
        "format_version": 2,
        "cpmlang_version": __version__,
        "skill": "pour",
        "skill_file": str(_skill()),
        "scene": "scene.npz",
        "constraints": [],
        "primitives": [],
        "sampler": {"name": "ddpm", "steps": 200, "seed": 0},
        "samples": [{"rank": 0, "poses": [eye, eye], "waypoints": [eye, eye]}],
    }


def _file(name: str, content: bytes | str) -> Callable[[Path], Path]:
    """A setup step: write ``content`` to ``<folder>/name``, return the path."""

    def write(folder: Path) -> Path:
        path = folder / name
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        return path

    return write


def _then(step: Callable[[Path], object], args: list[str]) -> Callable[[Path], list[str]]:
    """A setup: run ``step`` in the folder, then return ``args``."""

    def setup(folder: Path) -> list[str]:
        step(folder)
        return list(args)

    return setup


# --- probe classes --------------------------------------------------------------------------------


def skill_probes() -> list[Probe]:
    """Bad skill files for ``cpmlang check``: every message must name the file."""
    text = _skill().read_text() if _skill().is_file() else ""
    probes: list[Probe] = []

    def check(name: str, content: str | bytes, message: str | None = r"skill\.cpm", exit_codes=(1,), time_limit=TIME_LIMIT):
        probes.append(
            Probe(
                f"skill/{name}",
                _then(_file("skill.cpm", content), ["check", "skill.cpm"]),
                exit_codes,
                message,
                protect=("skill.cpm",),
                time_limit=time_limit,
            )
        )

    # truncations at 24 places through the shipped pour skill: each a syntax error somewhere
    cut_points = sorted({int(len(text) * k / 25) for k in range(1, 25)})
    for cut in cut_points:
        check(f"truncated-at-{cut}", text[:cut], r"skill\.cpm(:\d+:\d+)?:")
    check("empty", "")
    check("only-a-comment", "# nothing here\n")
    check("unknown-relation", "skill s(F, A) {\n    hover(rim(F), rim(A))\n}\n", r"skill\.cpm:2:\d+: .*hover")
    check("unknown-part", "skill s(F, A) {\n    align(spout(F), rim(A))\n}\n", r"skill\.cpm:2:\d+: .*spout")
    check("unknown-role", "skill s(F, A) {\n    align(rim(B), rim(A))\n}\n", r"skill\.cpm:2:\d+:")
    check(
        "duplicate-constraint", "skill s(F, A) {\n    align(rim(F), rim(A))\n    align(rim(F), rim(A))\n}\n", r"skill\.cpm:3:\d+:"
    )
    check("bad-weight", "skill s(F, A) {\n    align(rim(F), rim(A)) weight lots\n}\n", r"skill\.cpm:2:\d+:")
    check("negative-weight", "skill s(F, A) {\n    align(rim(F), rim(A)) weight -1\n}\n", r"skill\.cpm:2:\d+:")
    check("huge-weight", "skill s(F, A) {\n    align(rim(F), rim(A)) weight 1e400\n}\n", r"skill\.cpm:2:\d+:")
    check("learned-extra-role", "skill s(F, A, B) {\n    align(rim(F), rim(B))\n}\n", r"skill\.cpm:2:\d+: .*only analytic")
    check("missing-brace", "skill s(F, A) {\n    align(rim(F), rim(A))\n", r"skill\.cpm:\d+:\d+:")
    check("extends-missing-parent", "skill s(F, A) extends nothing_here {\n}\n", r"skill\.cpm:1:\d+: .*nothing_here")
    check("extends-itself", "skill skill(F, A) extends skill {\n}\n", r"skill\.cpm")
    check("invalid-utf8", b"skill s(F, A) {\n    align(rim(F), rim(A)) # \xff\xfe\n}\n", r"skill\.cpm: .*UTF-8")
    check("binary-garbage", bytes(range(256)) * 8, r"skill\.cpm")
    check("nul-bytes", "skill s(F, A) {\x00}\n", r"skill\.cpm")
    check("very-long-line", "skill s(F, A) {\n    align(rim(F), rim(A)) " + "#" * 200_000 + "\n}\n", None, (0, 1))
    many = "skill s(F, A) {\n" + "    align(rim(F), rim(A))\n" * 20_000 + "}\n"
    check("20k-duplicate-constraints", many, r"skill\.cpm:3:\d+:", time_limit=60)
    unknown = "skill s(F, A) {\n" + "".join(f"    rel{i}(rim(F), rim(A))\n" for i in range(20_000)) + "}\n"
    check("20k-unknown-relations", unknown, r"skill\.cpm:2:\d+:", time_limit=60)
    deep = "skill s(F, A) {\n    align(" + "rim(" * 5000 + "F" + ")" * 5001 + ", rim(A))\n}\n"
    check("deeply-nested-parts", deep, r"skill\.cpm")
    check("two-megabytes", "# " + "x" * (2 << 20) + "\n", r"skill\.cpm")

    probes.append(Probe("skill/missing-file", lambda f: ["check", "absent.cpm"], (1,), r"absent\.cpm"))
    probes.append(Probe("skill/a-directory", _then(lambda f: (f / "dir.cpm").mkdir(), ["check", "dir.cpm"]), (0, 1), None))
    probes.append(
        Probe("skill/unreadable", _then(lambda f: _unreadable(f / "secret.cpm"), ["check", "secret.cpm"]), (1,), r"secret\.cpm")
    )
    probes.append(
        Probe("skill/fifo", _then(lambda f: os.mkfifo(f / "pipe.cpm"), ["check", "pipe.cpm"]), (1,), r"pipe\.cpm", time_limit=30)
    )
    probes.append(Probe("skill/dev-zero", lambda f: ["check", "/dev/zero"], (1,), r"/dev/zero", time_limit=30))
    probes.append(
        Probe(
            "skill/fmt-write-keeps-a-bad-file",
            _then(_file("bad.cpm", "skill s(F, A) {"), ["fmt", "--write", "bad.cpm"]),
            (1,),
            r"bad\.cpm",
            protect=("bad.cpm",),
        )
    )
    probes.append(
        Probe(
            "skill/run-with-a-bad-skill",
            _then(
                lambda f: (_file("bad.cpm", "skill s(F, A) {")(f), _with_scene(f, [])), ["run", "bad.cpm", "--scene", "scene.npz"]
            ),
            (1,),
            r"bad\.cpm",
            protect=("scene.npz",),
        )
    )
    return probes


def _unreadable(path: Path) -> None:
    """A skill file the user cannot read (as root, who reads anything: a dangling symlink)."""
    path.write_text("skill s(F, A) {\n}\n")
    path.chmod(0)
    if os.access(path, os.R_OK):
        path.unlink()
        os.symlink("/nonexistent/elsewhere.cpm", path)


def _with_scene(folder: Path, args: list[str], arrays: dict | None = None) -> list[str]:
    _write_npz(folder / "scene.npz", arrays if arrays is not None else _scene_arrays())
    return args


def scene_probes() -> list[Probe]:
    """Bad scene files for ``cpmlang run``: every message must name the scene file, and the key where one is at fault."""
    probes: list[Probe] = []

    def scene(
        name: str,
        mutate: Callable[[dict], dict] | None = None,
        message: str | None = r"bad\.npz",
        exit_codes=(1,),
        raw: Callable[[Path], None] | None = None,
        args: tuple = (),
    ):
        def setup(folder: Path, mutate=mutate, raw=raw) -> list[str]:
            if raw is not None:
                raw(folder / "bad.npz")
            else:
                _write_npz(folder / "bad.npz", mutate(_scene_arrays()))
            return ["run", str(_skill()), "--scene", "bad.npz", "--samples", "1", "--out", "t.json", *args]

        probes.append(Probe(f"scene/{name}", setup, exit_codes, message, protect=("bad.npz",)))

    required = [
        "anchor_points",
        "function_points",
        "anchor_part_names",
        "anchor_part_masks",
        "function_part_names",
        "function_part_masks",
    ]
    for key in required:
        scene(f"missing-{key}", lambda d, k=key: {x: v for x, v in d.items() if x != k}, rf"bad\.npz: .*{key}")
    for key in ("anchor_points", "function_points"):
        scene(f"{key}-as-strings", lambda d, k=key: {**d, k: d[k].astype(str)}, rf"bad\.npz: .*'{key}'")
        scene(f"{key}-2d-columns", lambda d, k=key: {**d, k: d[k][:, :2]}, rf"bad\.npz: .*'{key}'")
        scene(f"{key}-flat", lambda d, k=key: {**d, k: d[k].reshape(-1)}, rf"bad\.npz: .*'{key}'")
        scene(f"{key}-nan", lambda d, k=key: {**d, k: _poison(d[k], np.nan)}, rf"bad\.npz: .*'{key}'")
        scene(f"{key}-inf", lambda d, k=key: {**d, k: _poison(d[k], np.inf)}, rf"bad\.npz: .*'{key}'")
        scene(f"{key}-1e30", lambda d, k=key: {**d, k: d[k] * np.float32(1e30)}, rf"bad\.npz|{key}", (1,))
        scene(f"{key}-empty", lambda d, k=key: _resize(d, k.split("_")[0], 0), rf"bad\.npz: .*{key.split('_')[0]}")
        scene(f"{key}-one-point", lambda d, k=key: _resize(d, k.split("_")[0], 1), r"bad\.npz|part|point", (0, 1))
        scene(f"{key}-identical", lambda d, k=key: {**d, k: np.repeat(d[k][:1], len(d[k]), axis=0)}, None, (0, 1))
        scene(f"{key}-float64", lambda d, k=key: {**d, k: d[k].astype(np.float64)}, None, (0, 1))
    for role in ("anchor", "function"):
        scene(
            f"{role}-masks-wrong-rows",
            lambda d, r=role: {**d, f"{r}_part_masks": d[f"{r}_part_masks"][:-5]},
            rf"bad\.npz: .*'{role}_part_masks'",
        )
        scene(
            f"{role}-masks-wrong-columns",
            lambda d, r=role: {**d, f"{r}_part_masks": d[f"{r}_part_masks"][:, :1]},
            rf"bad\.npz: .*{role}_part",
        )
        scene(
            f"{role}-masks-as-floats",
            lambda d, r=role: {**d, f"{r}_part_masks": d[f"{r}_part_masks"].astype(np.float32) * 0.5},
            rf"bad\.npz: .*'{role}_part_masks'",
        )
        scene(
            f"{role}-names-as-numbers",
            lambda d, r=role: {**d, f"{r}_part_names": np.arange(len(d[f"{r}_part_names"]))},
            rf"bad\.npz: .*'{role}_part_names'",
        )
        scene(
            f"{role}-names-duplicated",
            lambda d, r=role: {**d, f"{r}_part_names": np.array([d[f"{r}_part_names"][0]] * len(d[f"{r}_part_names"]))},
            r"bad\.npz|part",
            (1,),
        )
        scene(
            f"{role}-names-unknown",
            lambda d, r=role: {**d, f"{r}_part_names": np.array([f"thing{i}" for i in range(len(d[f"{r}_part_names"]))])},
            r"part|bad\.npz",
            (1,),
        )
        scene(
            f"{role}-empty-part",
            lambda d, r=role: {**d, f"{r}_part_masks": np.zeros_like(d[f"{r}_part_masks"])},
            r"bad\.npz|part",
            (1,),
        )
        scene(
            f"{role}-mesh-faces-out-of-range",
            lambda d, r=role: {**d, f"{r}_mesh_faces": d[f"{r}_mesh_faces"] + 10**6} if f"{r}_mesh_faces" in d else d,
            r"bad\.npz|mesh",
            (0, 1),
        )
    scene("format-version-99", lambda d: {**d, "format_version": np.array(99)}, r"bad\.npz: .*format_version")
    scene("format-version-string", lambda d: {**d, "format_version": np.array("one")}, r"bad\.npz: .*format_version")
    scene("category-as-number", lambda d: {**d, "function_category": np.array(3.5)}, r"bad\.npz: .*function_category", (1,))
    scene("extra-key-ignored", lambda d: {**d, "my_notes": np.array(["hello"])}, None, (0,))
    scene("extra-object-key-ignored", None, None, (0,), raw=_object_extra_key)
    scene(
        "f-overlapping-a",
        lambda d: {
            **d,
            "function_points": d["anchor_points"].copy(),
            "function_part_masks": np.ones((len(d["anchor_points"]), d["function_part_masks"].shape[1]), bool),
        },
        None,
        (0, 1),
    )
    scene("text-file", None, r"bad\.npz: not a scene file", raw=lambda p: p.write_text("anchor_points = 1,2,3\n"))
    scene("empty-file", None, r"bad\.npz", raw=lambda p: p.write_bytes(b""))
    scene("zip-of-text", None, r"bad\.npz", raw=_zip_of_text)
    scene("zip-bomb", None, r"bad\.npz", raw=_zip_bomb)
    scene("npy-not-npz", None, r"bad\.npz", raw=lambda p: np.save(open(p, "wb"), np.zeros((10, 3), np.float32)))
    for fraction in (0.1, 0.5, 0.9, 0.99):
        scene(f"truncated-at-{int(fraction * 100)}pct", None, r"bad\.npz", raw=lambda p, fr=fraction: _truncated_scene(p, fr))
    scene("missing-file", None, r"bad\.npz: no such scene file", raw=lambda p: None)
    return probes


def _poison(points: np.ndarray, value: float) -> np.ndarray:
    points = points.copy()
    points[len(points) // 2, 1] = value
    return points


def _resize(arrays: dict, role: str, count: int) -> dict:
    arrays = dict(arrays)
    arrays[f"{role}_points"] = arrays[f"{role}_points"][:count]
    arrays[f"{role}_part_masks"] = arrays[f"{role}_part_masks"][:count]
    return arrays


def _object_extra_key(path: Path) -> None:
    arrays = _scene_arrays()
    with zipfile.ZipFile(path, "w") as archive:
        for key, value in arrays.items():
            with archive.open(f"{key}.npy", "w") as member:
                np.lib.format.write_array(member, value)
        with archive.open("my_objects.npy", "w") as member:
            np.lib.format.write_array(member, np.array([{"a": 1}, None], dtype=object), allow_pickle=True)


def _zip_of_text(path: Path) -> None:
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("anchor_points.npy", "not an array")


def _zip_bomb(path: Path) -> None:
    """An archive of ~1 MB whose ``anchor_points`` declare (and inflate to) ~1.3 GB of zeros."""
    rows = (1300 << 20) // 12
    header = {"descr": "<f4", "fortran_order": False, "shape": (rows, 3)}
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=9) as archive:
        with archive.open("anchor_points.npy", "w", force_zip64=True) as member:
            np.lib.format.write_array_header_1_0(member, header)
            chunk = bytes(1 << 24)
            for _ in range((rows * 12) // len(chunk)):
                member.write(chunk)
            member.write(bytes((rows * 12) % len(chunk)))
        for key, value in _scene_arrays().items():
            if key != "anchor_points":
                with archive.open(f"{key}.npy", "w") as member:
                    np.lib.format.write_array(member, value)


def _truncated_scene(path: Path, fraction: float) -> None:
    _write_npz(path, _scene_arrays())
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])


def trajectory_probes() -> list[Probe]:
    """Bad trajectory files for ``cpmlang eval``: every message must name the trajectory file."""
    probes: list[Probe] = []

    def trajectory(
        name: str,
        mutate: Callable[[dict], object] | None,
        message: str | None = r"bad\.json",
        exit_codes=(1,),
        raw: bytes | None = None,
        time_limit: float = TIME_LIMIT,
    ):
        def setup(folder: Path, mutate=mutate, raw=raw) -> list[str]:
            _with_scene(folder, [])
            if raw is not None:
                (folder / "bad.json").write_bytes(raw)
            else:
                (folder / "bad.json").write_text(json.dumps(mutate(_valid_trajectory(folder))))
            return ["eval", "--scene", "scene.npz", "--traj", "bad.json"]

        probes.append(
            Probe(f"trajectory/{name}", setup, exit_codes, message, protect=("bad.json", "scene.npz"), time_limit=time_limit)
        )

    for key in ("format_version", "skill", "samples"):
        trajectory(f"missing-{key}", lambda d, k=key: {x: v for x, v in d.items() if x != k}, rf"bad\.json: .*{key}")
    for key in ("sampler", "constraints"):  # a record of how the samples were made: eval does without it
        trajectory(f"missing-{key}", lambda d, k=key: {x: v for x, v in d.items() if x != k}, None, (0,))
    trajectory("version-3", lambda d: {**d, "format_version": 3}, r"bad\.json: .*format_version")
    trajectory("version-string", lambda d: {**d, "format_version": "2"}, r"bad\.json: .*format_version")
    trajectory("samples-empty", lambda d: {**d, "samples": []}, r"bad\.json: .*samples")
    trajectory("samples-not-a-list", lambda d: {**d, "samples": {"rank": 0}}, r"bad\.json: .*samples")

    def pose(value):
        return lambda d: {**d, "samples": [{**d["samples"][0], "poses": value}]}

    eye = np.eye(4)
    trajectory("pose-3x3", pose([np.eye(3).tolist()] * 2), r"bad\.json: .*poses")
    trajectory("one-pose", pose([eye.tolist()]), r"bad\.json: .*poses")
    # any number of key poses from 2 reads, but one number for every sample of a file
    trajectory(
        "key-poses-differ",
        lambda d: {**d, "samples": [d["samples"][0], {**d["samples"][0], "rank": 1, "poses": [eye.tolist()] * 3}]},
        r"bad\.json: .*samples\[1\]\.poses",
    )
    trajectory("pose-strings", pose([[["a"] * 4] * 4] * 2), r"bad\.json: .*poses")
    trajectory("pose-nan", pose([eye.tolist(), _with(eye, (0, 3), float("nan"))]), r"bad\.json: .*poses")
    trajectory("pose-not-rigid", pose([eye.tolist(), (eye * 2).tolist()]), r"bad\.json: .*poses")
    trajectory("pose-reflection", pose([eye.tolist(), np.diag([1.0, 1, -1, 1]).tolist()]), r"bad\.json: .*poses")
    trajectory("pose-bad-last-row", pose([eye.tolist(), _with(eye, (3, 0), 1.0)]), r"bad\.json: .*poses")
    for metres in (100, 1000, 1e6, 1e9, 1e300):
        trajectory(
            f"translated-{metres:g}m",
            pose([eye.tolist(), _with(eye, (0, 3), float(metres))]),
            r"bad\.json|travel|far",
            time_limit=60,
        )
    trajectory("rank-string", lambda d: {**d, "samples": [{**d["samples"][0], "rank": "first"}]}, r"bad\.json: .*rank")
    trajectory("top-level-list", lambda d: [d], r"bad\.json: .*JSON object")
    trajectory("not-json", None, r"bad\.json: .*JSON", raw=b"{format_version: 2,")
    trajectory("empty-file", None, r"bad\.json", raw=b"")
    trajectory("invalid-utf8", None, r"bad\.json", raw=b'{"skill": "\xff"}')
    trajectory("deeply-nested", None, r"bad\.json", raw=b"[" * 200_000 + b"]" * 200_000, time_limit=60)
    trajectory("huge-number", lambda d: {**d, "format_version": 10**400}, r"bad\.json")
    trajectory("unknown-skill-task-from-the-categories", lambda d: {**d, "skill": "juggle"}, r"pour: mean score", (0,))
    probes.append(
        Probe(
            "trajectory/missing-file",
            lambda f: _with_scene(f, ["eval", "--scene", "scene.npz", "--traj", "absent.json"]),
            (1,),
            r"absent\.json",
        )
    )
    probes.append(
        Probe(
            "trajectory/a-directory",
            _then(lambda f: ((f / "t.json").mkdir(), _with_scene(f, [])), ["eval", "--scene", "scene.npz", "--traj", "t.json"]),
            (1,),
            r"t\.json",
        )
    )
    probes.append(Probe("trajectory/scene-without-meshes", _scene_without_meshes, (1,), r"mesh"))
    return probes


def _with(matrix: np.ndarray, index: tuple[int, int], value: float) -> list:
    out = matrix.copy()
    out[index] = value
    return out.tolist()


def _scene_without_meshes(folder: Path) -> list[str]:
    """A scene with neither meshes nor what regenerates them (a generated object's seed and pose)."""
    arrays = {k: v for k, v in _scene_arrays().items() if not any(w in k for w in ("mesh", "seed", "pose"))}
    _write_npz(folder / "scene.npz", arrays)
    (folder / "t.json").write_text(json.dumps(_valid_trajectory(folder)))
    return ["eval", "--scene", "scene.npz", "--traj", "t.json"]


def weights_probes() -> list[Probe]:
    """Damaged primitive folders on ``$CPMLANG_PRIMITIVES``: every message must name the folder or file."""
    probes: list[Probe] = []
    env = {"CPMLANG_PRIMITIVES": "{folder}/reg"}

    def damaged(name: str, damage: Callable[[Path], None], message: str = r"reg/align", exit_codes=(1,)):
        def setup(folder: Path, damage=damage) -> list[str]:
            from cpmlang.paths import shipped_primitives_dir

            shutil.copytree(shipped_primitives_dir() / "align", folder / "reg" / "align")
            damage(folder / "reg" / "align")
            return _with_scene(folder, ["run", str(_skill()), "--scene", "scene.npz", "--samples", "1", "--out", "t.json"])

        probes.append(Probe(f"weights/{name}", setup, exit_codes, message, env=env))

    def edit_config(change: Callable[[dict], None]) -> Callable[[Path], None]:
        def apply(folder: Path) -> None:
            config = json.loads((folder / "config.json").read_text())
            change(config)
            (folder / "config.json").write_text(json.dumps(config))

        return apply

    damaged("flipped-byte", lambda f: _flip_byte(f / "model.safetensors", 0.6))
    damaged("flipped-header-byte", lambda f: _flip_byte(f / "model.safetensors", 0.0001))
    damaged("truncated-weights", lambda f: (f / "model.safetensors").write_bytes((f / "model.safetensors").read_bytes()[:1000]))
    damaged("empty-weights", lambda f: (f / "model.safetensors").write_bytes(b""))
    damaged("weights-are-text", lambda f: (f / "model.safetensors").write_text("weights"))
    damaged("no-config", lambda f: (f / "config.json").unlink())
    damaged("config-not-json", lambda f: (f / "config.json").write_text("{"))
    damaged("config-is-a-list", lambda f: (f / "config.json").write_text("[]"))
    damaged("config-without-sha256", edit_config(lambda c: c.get("weights", {}).pop("sha256", None)))
    damaged("config-wrong-sha256", edit_config(lambda c: c.setdefault("weights", {}).update(sha256="0" * 64)))
    for key, value in (
        ("ff_dim", 10**9),
        ("num_points", 10**9),
        ("hidden_dim", "wide"),
        ("num_layers", None),
        ("num_heads", [2]),
    ):
        damaged(f"config-{key}-{str(value)[:8]}", edit_config(lambda c, k=key, v=value: _set_model_key(c, k, v)))
    damaged("config-unknown-key", edit_config(lambda c: _set_model_key(c, "turbo", True)))
    damaged("spec-not-yaml", lambda f: (f / "spec.yaml").write_text("name: [align\n"), r"reg/align/spec\.yaml")
    damaged(
        "spec-missing-signature", lambda f: (f / "spec.yaml").write_text("name: align\ndescription: x\n"), r"reg/align/spec\.yaml"
    )
    damaged(
        "spec-wrong-name",
        lambda f: (f / "spec.yaml").write_text("name: other\ndescription: x\nsignature: [function, anchor]\n"),
        r"reg/align/spec\.yaml",
    )
    damaged("untrained", lambda f: (f / "model.safetensors").unlink(), r"align")
    probes.append(
        Probe(
            "weights/primitives-path-missing",
            lambda f: _with_scene(f, ["run", str(_skill()), "--scene", "scene.npz"]),
            (1,),
            r"CPMLANG_PRIMITIVES",
            env={"CPMLANG_PRIMITIVES": "{folder}/nowhere"},
        )
    )
    probes.append(Probe("weights/segmenter-flipped-byte", _damaged_segmenter, (1,), r"seg"))
    probes.append(
        Probe(
            "weights/resume-pickle",
            _pickled_checkpoint,
            (1,),
            r"last\.ckpt: refused",
            absent=("PWNED",),
            env={"TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD": "1"},
            time_limit=120,
        )
    )
    return probes


def _set_model_key(config: dict, key: str, value) -> None:
    target = config.get("model", config)
    target[key] = value


def _flip_byte(path: Path, where: float) -> None:
    data = bytearray(path.read_bytes())
    index = max(8, int(len(data) * where))
    data[index] ^= 0x40
    path.write_bytes(bytes(data))


def _damaged_segmenter(folder: Path) -> list[str]:
    from cpmlang.paths import shipped_weights_dir

    shutil.copytree(shipped_weights_dir() / "segmenter", folder / "seg")
    _flip_byte(folder / "seg" / "model.safetensors", 0.5)
    arrays = {k: v for k, v in _scene_arrays().items() if "part" not in k}
    _write_npz(folder / "scene.npz", arrays)
    return ["segment", "scene.npz", "-o", "out.npz", "--weights", "seg"]


def _pickled_checkpoint(folder: Path) -> list[str]:
    """A ``last.ckpt`` whose pickle would create a file: ``--resume`` must refuse it, even with
    torch's opt-out variable set."""
    import pickle

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {folder / 'PWNED'}",))

    run_dir = folder / "run" / "checkpoints"
    run_dir.mkdir(parents=True)
    (run_dir / "last.ckpt").write_bytes(pickle.dumps({"state_dict": Payload()}))
    _tiny_examples(folder / "data")
    return [
        "train",
        "primitive",
        "align",
        "--data",
        "data",
        "--config",
        "tiny",
        "--resume",
        "--run-dir",
        "run",
        "--out",
        "out/align",
        "--no-progress",
        "--threads",
        "1",
    ]


def _tiny_examples(data: Path) -> None:
    """The smallest dataset ``train primitive align`` reads (demonstrations, splits, examples),
    made as a user makes one."""
    subprocess.run(
        command(["data", "generate", "--task", "pour", "--num", "6", "--workers", "1", "--shard-size", "6", "--out", str(data)]),
        check=True,
        capture_output=True,
        timeout=TIME_LIMIT,
    )


def cloud_probes() -> list[Probe]:
    """Bad raw clouds for ``cpmlang run --cloud``: every message must name the cloud file or the option."""
    probes: list[Probe] = []

    def cloud(
        name: str,
        write: Callable[[Path], str],
        message: str | None = r"cloud",
        exit_codes=(1,),
        extra: tuple = (),
        time_limit=TIME_LIMIT,
    ):
        def setup(folder: Path, write=write, extra=extra) -> list[str]:
            path = write(folder)
            return ["run", str(_skill("safe_place")), "--cloud", path, "--out", "t.json", "--samples", "1", *extra]

        probes.append(Probe(f"cloud/{name}", setup, exit_codes, message, time_limit=time_limit))

    def npz(points, key="points"):
        def write(folder: Path) -> str:
            np.savez(folder / "cloud.npz", **{key: points})
            return "cloud.npz"

        return write

    def ply(text: bytes):
        def write(folder: Path) -> str:
            (folder / "cloud.ply").write_bytes(text)
            return "cloud.ply"

        return write

    cloud(
        "header-only-ply",
        ply(b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n"),
    )
    cloud("ply-missing-header-end", ply(b"ply\nformat ascii 1.0\nelement vertex 3\n"))
    cloud("ply-garbage", ply(b"\x00\x01 not a ply"))
    cloud(
        "ply-too-few-rows",
        ply(
            b"ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n"
        ),
    )
    cloud(
        "ply-strings",
        ply(
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\na b c\n"
        ),
    )
    cloud("npz-strings", npz(np.array([["a", "b", "c"]] * 10)))
    cloud("npz-wrong-key", npz(np.zeros((10, 3), np.float32), key="xyz"))
    cloud("npz-2-columns", npz(np.zeros((10, 2), np.float32)))
    cloud("npz-empty", npz(np.zeros((0, 3), np.float32)))
    cloud("npz-one-point", npz(np.zeros((1, 3), np.float32)))
    cloud("npz-nan", npz(np.full((100, 3), np.nan, np.float32)))
    cloud("npz-inf", npz(np.full((100, 3), np.inf, np.float32)))
    cloud("npz-flat-plane-only", npz(_plane(20_000)))
    cloud("npz-noise-ball", npz(np.random.default_rng(0).normal(size=(5000, 3)).astype(np.float32)))
    cloud("unknown-suffix", lambda f: _file("cloud.xyz", "0 0 0\n")(f).name)
    cloud("missing-file", lambda f: "absent.ply", r"absent\.ply")
    cloud("nan-hint", _raw_table, r"--function-near", (1, 2), extra=("--function-near", "nan,0,0"))
    cloud("two-number-hint", _raw_table, r"--anchor-near", (1, 2), extra=("--anchor-near", "1,2"))
    cloud("word-hint", _raw_table, r"--function-near", (1, 2), extra=("--function-near", "here"))
    cloud("vga-depth-frame", _vga_cloud, None, (0, 1), time_limit=240)
    return probes


def _plane(count: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    points = np.zeros((count, 3), np.float32)
    points[:, :2] = rng.uniform(-0.5, 0.5, size=(count, 2))
    return points


def _raw_table(folder: Path) -> str:
    from cpmlang.perception.raw_scene import save_cloud, table_cloud
    from cpmlang.sim import make_scene

    save_cloud(table_cloud(make_scene("fork", "cup", 3)), folder / "table.ply")
    return "table.ply"


def _vga_cloud(folder: Path) -> str:
    """A raw table cloud of one VGA depth frame's size (~338k points): a scene's table cloud
    upsampled with 1 mm jitter."""
    from cpmlang.perception.raw_scene import table_cloud
    from cpmlang.sim import make_scene

    points = np.asarray(table_cloud(make_scene("fork", "cup", 3)), dtype=np.float32)
    rng = np.random.default_rng(0)
    index = rng.integers(0, len(points), 338_000)
    big = points[index] + rng.normal(scale=0.001, size=(len(index), 3)).astype(np.float32)
    np.savez(folder / "vga.npz", points=big)
    return "vga.npz"


def argument_probes() -> list[Probe]:
    """Bad command-line values: usage errors (exit 2) that name the option, or user errors (1) that name the path."""
    probes: list[Probe] = []

    def run_args(name: str, extra: list[str], message: str, exit_codes=(2,)):
        probes.append(
            Probe(
                f"arguments/run-{name}",
                lambda f, e=extra: _with_scene(f, ["run", str(_skill()), "--scene", "scene.npz", *e]),
                exit_codes,
                message,
                protect=("scene.npz",),
            )
        )

    for value in ("0", "-3", "1000000", "2.5", "many", ""):
        run_args(f"samples-{value or 'empty'}", ["--samples", value], r"--samples")
    for value in ("0", "-1", "x"):
        run_args(f"steps-{value}", ["--steps", value], r"--steps")
    run_args("steps-500", ["--steps", "500", "--out", "t.json"], r"--steps|500 steps", (1,))
    for value in ("-1", "4294967296", "seed"):
        run_args(f"seed-{value}", ["--seed", value], r"--seed")
    for value in ("0", "-2"):
        run_args(f"threads-{value}", ["--threads", value], r"--threads")
    run_args("unknown-sampler", ["--sampler", "ddpn"], r"ddpn.*did you mean 'ddpm'", (1,))
    run_args("abbreviated-option", ["--sampl", "ddpm"], r"--sampl")
    run_args("out-is-the-scene", ["--out", "scene.npz"], r"--out scene\.npz: that is an input", (1,))
    run_args("out-is-a-directory", ["--out", "."], r"--out|\.", (1,))
    run_args("out-in-a-missing-unwritable-place", ["--out", "/proc/cpmlang/t.json"], r"/proc/cpmlang", (1,))
    run_args("render-unwritable", ["--render", "/proc/cpmlang.png", "--out", "t.json"], r"/proc/cpmlang", (1,))
    run_args("export-bad-suffix", ["--export", "x.obj"], r"x\.obj", (1,))
    run_args("both-scene-and-cloud", ["--cloud", "c.ply"], r"--cloud")

    def cli(name: str, args: list[str], message: str, exit_codes=(2,)):
        probes.append(Probe(f"arguments/{name}", lambda f, a=args: list(a), exit_codes, message))

    cli("unknown-command", ["rn"], r"did you mean 'run'")
    cli("no-skill", ["run"], r"skill|--scene")
    cli("train-zero-steps", ["train", "primitive", "align", "--max-steps", "0"], r"--max-steps")
    cli("train-negative-devices", ["train", "primitive", "align", "--devices", "-1"], r"--devices")
    cli("train-unknown-primitive", ["train", "primitive", "hover", "--max-steps", "1"], r"hover", (1,))
    cli("train-bad-max-time", ["train", "primitive", "align", "--max-time", "soon"], r"--max-time", (1,))
    cli(
        "train-bad-accelerator",
        ["train", "primitive", "align", "--accelerator", "tpu", "--max-steps", "1", "--out", "o/align"],
        r"tpu",
        (1,),
    )
    cli("data-zero-num", ["data", "generate", "--task", "pour", "--num", "0"], r"--num")
    cli("data-unknown-task", ["data", "generate", "--task", "juggle", "--num", "1"], r"--task")
    cli("data-negative-workers", ["data", "generate", "--task", "pour", "--num", "1", "--workers", "-1"], r"--workers")
    cli(
        "data-ray-address-without-ray",
        ["data", "generate", "--task", "pour", "--num", "1", "--ray-address", "x:1"],
        r"--ray-address",
        (1, 2),
    )
    cli("bench-zero-workers", ["bench", "tables", "--workers", "0"], r"--workers")
    cli("scene-unknown-category", ["scene", "make", "--function", "teapot", "--anchor", "bowl", "-o", "s.npz"], r"teapot", (1, 2))
    cli(
        "scene-zero-cameras",
        ["scene", "make", "--function", "mug", "--anchor", "bowl", "--cameras", "0", "-o", "s.npz"],
        r"--cameras",
    )
    cli(
        "scene-negative-noise",
        ["scene", "make", "--function", "mug", "--anchor", "bowl", "--noise", "-1", "-o", "s.npz"],
        r"--noise|noise",
        (1, 2),
    )
    cli("eval-missing-scene", ["eval", "--scene", "absent.npz", "--traj", "absent.json"], r"absent\.(npz|json)", (1,))
    cli("primitives-missing-root", ["primitives", "--root", "nowhere"], r"nowhere", (1,))
    cli("segment-missing-scene", ["segment", "absent.npz", "-o", "x.npz"], r"absent\.npz", (1,))
    cli("version", ["--version"], r"cpmlang \d", (0,))
    probes.append(
        Probe(
            "arguments/demo-folder-is-a-file",
            _then(_file("demo", "mine"), ["demo"]),
            (1,),
            r"demo: exists and is not a folder",
            protect=("demo",),
        )
    )
    probes.append(
        Probe(
            "arguments/demo-out-dir-under-a-file",
            _then(_file("x", "mine"), ["demo", "--out-dir", "x/demo"]),
            (1,),
            r"x",
            protect=("x",),
        )
    )
    return probes


def signal_probes() -> list[Probe]:
    """Ctrl-C and SIGTERM during work: exit 130 / 143, no traceback from the command or its workers."""
    probes = []
    for name, number, status in (("sigint", signal.SIGINT, 130), ("sigterm", signal.SIGTERM, 143)):
        for what, args in (
            ("data-generate", ["data", "generate", "--task", "safe_place", "--num", "200", "--workers", "2", "--out", "d"]),
            ("run", None),
        ):
            probes.append(
                Probe(
                    f"signals/{what}-{name}",
                    (
                        lambda f, a=args: (
                            a
                            if a
                            else _with_scene(
                                f,
                                [
                                    "run",
                                    str(_skill()),
                                    "--scene",
                                    "scene.npz",
                                    "--samples",
                                    "200",
                                    "--sampler",
                                    "ddpm",
                                    "--out",
                                    "t.json",
                                ],
                            )
                        )
                    ),
                    (status,),
                    None,
                    run=_interrupt(number),
                    time_limit=120,
                )
            )
    probes.append(
        Probe("signals/closed-pipe", lambda f: ["check", "--json", str(_skill().parent)], (141,), None, run=_close_pipe)
    )
    return probes


def _start(probe: Probe, folder: Path, args: list[str], **options) -> subprocess.Popen:
    """The probe's command started in ``folder`` with the probe's environment and memory cap, its
    output piped (``options`` go to :class:`subprocess.Popen`)."""
    return subprocess.Popen(
        command(args),
        cwd=folder,
        env=_environment(probe, folder),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        preexec_fn=_limit_memory,
        **options,
    )


def _interrupt(number: int):
    """A runner that signals the command once it is working: SIGINT to its whole process group, as
    Ctrl-C in a terminal does (workers included), SIGTERM to the command, as ``kill PID`` does."""

    def run(probe: Probe, folder: Path, args: list[str]) -> tuple[int | None, str]:
        process = _start(probe, folder, args, stdin=subprocess.DEVNULL, start_new_session=True)
        time.sleep(6.0)  # past the imports, into the work
        if number == signal.SIGINT:
            os.killpg(process.pid, number)
        else:
            process.send_signal(number)
        try:
            out, err = process.communicate(timeout=probe.time_limit)
        except subprocess.TimeoutExpired:
            process.kill()
            out, err = process.communicate()
            return None, _text(err) + _text(out)
        return process.returncode, _text(err) + "\n" + _text(out)

    return run


def _close_pipe(probe: Probe, folder: Path, args: list[str]) -> tuple[int | None, str]:
    process = _start(probe, folder, args)
    process.stdout.close()
    _, err = process.communicate(timeout=probe.time_limit)
    return process.returncode, _text(err)


def writer_probes() -> list[Probe]:
    """Two processes writing the same output at once: both finish, and the file is whole."""

    def together(probe: Probe, folder: Path, commands: list[list[str]]) -> tuple[int, str]:
        """Start every command at once, wait for all: (the worst exit status, all output)."""
        processes = [_start(probe, folder, args) for args in commands]
        outputs = [_text(b"".join(p.communicate(timeout=probe.time_limit)[::-1])) for p in processes]
        return max(p.returncode for p in processes), "\n".join(outputs)

    def two_runs(probe: Probe, folder: Path, args: list[str]) -> tuple[int | None, str]:
        status, output = together(probe, folder, [[*args, "--seed", str(seed)] for seed in (0, 1)])
        from cpmlang.errors import CpmError
        from cpmlang.trajectory import load_trajectory

        try:
            load_trajectory(folder / "t.json")
        except CpmError as error:
            return 99, f"the file both wrote is not a whole trajectory: {error}"
        return status, output

    def two_generates(probe: Probe, folder: Path, args: list[str]) -> tuple[int | None, str]:
        status, output = together(probe, folder, [args, args])
        from cpmlang.data.generate import load_demonstrations

        try:
            load_demonstrations(folder / "d")
        except Exception as error:  # noqa: BLE001
            return 99, f"the dataset both wrote does not load: {type(error).__name__}: {error}"
        return status, output

    return [
        Probe(
            "writers/two-runs-one-trajectory",
            lambda f: _with_scene(f, ["run", str(_skill()), "--scene", "scene.npz", "--out", "t.json"]),
            (0,),
            None,
            run=two_runs,
            time_limit=120,
        ),
        Probe(
            "writers/two-data-generates-one-folder",
            lambda f: [
                "data",
                "generate",
                "--task",
                "safe_place",
                "--num",
                "40",
                "--workers",
                "1",
                "--out",
                "d",
                "--shard-size",
                "10",
            ],
            (0,),
            None,
            run=two_generates,
            time_limit=180,
        ),
    ]


def all_probes() -> list[Probe]:
    """Every probe, by class."""
    return [
        *skill_probes(),
        *scene_probes(),
        *trajectory_probes(),
        *weights_probes(),
        *cloud_probes(),
        *argument_probes(),
        *signal_probes(),
        *writer_probes(),
    ]


# --- report ---------------------------------------------------------------------------------------


def summarise(results: list[ProbeResult]) -> dict:
    """Counts by class and outcome."""
    by_kind: dict[str, dict[str, int]] = {}
    for result in results:
        counts = by_kind.setdefault(result.name.split("/", 1)[0], dict.fromkeys(OUTCOMES, 0))
        counts[result.outcome] += 1
    total = dict.fromkeys(OUTCOMES, 0)
    for counts in by_kind.values():
        for outcome, count in counts.items():
            total[outcome] += count
    return {"by_class": by_kind, "total": total, "probes": len(results)}


def markdown(results: list[ProbeResult], summary: dict) -> str:
    lines = [
        "# Robustness probes",
        "",
        f"{summary['probes']} probes (`cpmlang/bench/robustness.py`): bad skill, scene, trajectory, weights and cloud files, "
        "bad arguments, signals during work and concurrent writers, each run as `python -m cpmlang ...` in its own process "
        f'under a {MEMORY_LIMIT >> 30} GiB address-space cap and a time limit. "clear error": the expected exit status, a '
        'message naming the file, key or option, no traceback; "ok": a probe that must succeed did.',
        "",
        "| class | probes | ok | clear error | traceback | hang | crash | data lost |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for kind, counts in summary["by_class"].items():
        lines.append(f"| {kind} | {sum(counts.values())} | " + " | ".join(str(counts[o]) for o in OUTCOMES) + " |")
    total = summary["total"]
    lines.append(f"| **all** | {summary['probes']} | " + " | ".join(str(total[o]) for o in OUTCOMES) + " |")
    bad = [r for r in results if r.outcome not in ("ok", "clear error")]
    lines += ["", "## Not clear" if bad else "Every probe ended as expected.", ""]
    for result in bad:
        lines.append(f"- `{result.name}`: {result.outcome} (exit {result.status}): {result.detail[-300:]!r}")
    slow = sorted(results, key=lambda r: -r.seconds)[:5]
    lines += ["", "Slowest probes: " + ", ".join(f"`{r.name}` {r.seconds:.1f} s" for r in slow) + "."]
    return "\n".join(lines)


def run_benchmark(out_dir: str | Path | None = None, workers: int = 2, only: str | None = None) -> tuple[Path, Path]:
    """``cpmlang bench robustness``: run the probes, write ``results/robustness.{json,md}``."""
    from cpmlang.bench.report import write_result

    probes = [p for p in all_probes() if not only or re.search(only, p.name)]
    results = run_probes(
        probes, workers=workers, progress=lambda r: print(f"{r.outcome:>11}  {r.seconds:5.1f} s  {r.name}", flush=True)
    )
    summary = summarise(results)
    return write_result("robustness", {**summary, "results": [r.to_dict() for r in results]}, markdown(results, summary), out_dir)
