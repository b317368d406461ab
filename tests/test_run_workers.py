"""Tree-building worker processes: they end with their parent (also when it is killed with
kill -9), and they are spawned, so that locks held by the parent's other threads do not
hang them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

BUILD = textwrap.dedent(
    """
    import sys
    from fibrewrap.cli import demo_scene
    from fibrewrap.scene import build_bodies, load_bodies, load_scene

    scene = load_scene(demo_scene())
    loaded = load_bodies(scene)
    print("loaded", flush=True)
    build_bodies(scene, loaded, cache_dir=None, workers=2)  # four burst trees: many seconds
    """
)


def children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_kill_9_of_the_parent_ends_the_tree_builders():
    pytest.importorskip("myo_sim")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    proc = subprocess.Popen(
        [sys.executable, "-c", BUILD], stdout=subprocess.PIPE, text=True, env=env
    )
    try:
        assert proc.stdout.readline().strip() == "loaded"
        deadline = time.monotonic() + 30
        workers: list[int] = []
        while len(workers) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
            workers = children(proc.pid)
        assert len(workers) >= 2, "no worker processes started"
        time.sleep(1.0)  # the workers are building
        assert all(alive(w) for w in workers)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 5
        while any(alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        left = [w for w in workers if alive(w)]
        for w in left:  # clean up after a failure: only the processes this test started
            os.kill(w, signal.SIGKILL)
        assert not left, f"workers {left} outlived their parent"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


HELD_LOCK = textwrap.dedent(
    """
    import sys, threading
    from pathlib import Path
    import trimesh
    from numba.core.compiler_lock import global_compiler_lock
    from fibrewrap.scene import build_bodies, load_bodies, load_scene

    folder = Path(sys.argv[1])
    for name, x in (("a", -8.0), ("b", 8.0)):
        trimesh.creation.box(extents=(10.0, 10.0, 10.0)).apply_translation(
            (x, -6.0, 0.0)).export(folder / f"{name}.stl")
    body = '[[body]]\\nname = "{0}"\\nmesh = "{0}.stl"\\n' \\
           'tree = {{ method = "burst", levels = 2, branching = 4, samples = 100 }}\\n'
    (folder / "scene.toml").write_text(
        'units = "mm"\\n' + body.format("a") + body.format("b")
        + '[[fibre]]\\nname = "f"\\norigin = { body = "a", point = [-14.0, 0.0, 0.0] }\\n'
        'insertion = { body = "b", point = [14.0, 0.0, 0.0] }\\nspheres = 10\\nradius = 0.5\\n'
        'material = { law = "funk", A = 5.0, B = 40.0 }\\nrest_length = 27.0\\n')
    scene = load_scene(folder / "scene.toml")
    loaded = load_bodies(scene)
    held, done = threading.Event(), threading.Event()

    def hold():
        with global_compiler_lock:  # as a thread loading compiled kernels holds it
            held.set()
            done.wait(60.0)

    threading.Thread(target=hold, daemon=True).start()
    held.wait()
    build_bodies(scene, loaded, cache_dir=None, workers=2)
    done.set()
    print("built", flush=True)
    """
)


def test_trees_build_in_workers_while_another_thread_holds_numbas_lock(tmp_path):
    # a run loads the solver's kernels in a thread (fibrewrap.solve.warmup) while its trees
    # are built: a forked worker would inherit numba's compiler lock held, and the burst
    # builder's first compiled call would wait for it forever; the workers are spawned
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-c", HELD_LOCK, str(tmp_path)], capture_output=True,
                          text=True, env=env, timeout=120, check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "built"
