"""Headless GL for the tests (EGL first, OSMesa as fallback, chosen before mujoco is imported), and one
torch thread per test process."""

import getpass
import os
import subprocess
import sys
import tempfile

import pytest

_PROBE = ("import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\"1\"/>"
          "</worldbody></mujoco>'); r = mujoco.Renderer(m, 8, 8); r.update_scene(mujoco.MjData(m)); r.render()")

# Mesa's shader cache, in a temporary folder (the home may be read-only): with the cache off, llvmpipe
# compiled the same shaders again for each environment's first frame, about 1 CPU-s of every `mjland.load`
# that renders. Set before the probe below, so it and every test subprocess inherit it.
os.environ.setdefault("MESA_SHADER_CACHE_DISABLE", "false")
os.environ.setdefault("MESA_SHADER_CACHE_DIR",
                      os.path.join(tempfile.gettempdir(), f"mjland-tests-mesa-shader-cache-{getpass.getuser()}"))
# llvmpipe still JIT-compiles some code for each new GL context (the cache does not hold it): without
# LLVM's optimisation passes that took about a quarter less CPU, with the same pixels (checked on every task,
# the looks and a video's chase view).
os.environ.setdefault("GALLIVM_PERF", "nopt")


def _pick_backend():
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    for backend in ("egl", "osmesa"):
        env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
        if subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=120).returncode == 0:
            return backend
    return "egl"   # rendering tests then fail with mjland's message naming the packages to install


GL_BACKEND = _pick_backend()
os.environ["MUJOCO_GL"] = GL_BACKEND
os.environ.setdefault("PYOPENGL_PLATFORM", GL_BACKEND)
# The tests' networks are tiny: a second intra-op thread buys nothing there, and on a busy machine its
# spin-waiting made one test ten times slower. Set before torch loads, so test subprocesses inherit it.
os.environ.setdefault("OMP_NUM_THREADS", "1")


# Modules of long tests (training runs, the experiments' reports and probes), run first: a worker's queue
# then ends with short tests, not with one the other worker waits for.
SLOW_FIRST = ("experiments/tests/", "tests/test_training.py")


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: not item.nodeid.startswith(SLOW_FIRST))   # stable: modules stay together


def pytest_report_header(config):
    return f"MUJOCO_GL={GL_BACKEND}"


@pytest.fixture(scope="session")
def case1_env():
    """One shared land_case1 environment with the privileged state (a GL context costs ~0.25 s)."""
    import mjland
    return mjland.load("land_case1", state=True, seed=0)


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Puts torch back to one thread after a test that trained with more (`train` sets the count)."""
    yield
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
