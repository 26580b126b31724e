"""The package as users install it: a wheel that holds every config, and an installed
(not editable) procrl that trains from any working directory."""

from __future__ import annotations

import site
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

from procrl.files import CONF_DIR, CONFIG_FILE, METRICS_FILE

ROOT = Path(__file__).resolve().parents[1]
NO_BASELINES = ("baselines.pi=false", "baselines.optimum=false")  # the reports: test_evaluate


def test_the_top_level_conf_folder_is_the_packages_configs():
    assert (ROOT / "conf").resolve() == CONF_DIR.resolve()
    assert CONF_DIR.parent.name == "procrl" and (CONF_DIR / "config.yaml").is_file()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    command = [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation"]
    subprocess.run([*command, "-q", "-w", str(out)], check=True, timeout=300)
    (built,) = out.glob("procrl-*.whl")
    return built


@pytest.mark.slow
def test_the_wheel_holds_every_config(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    configs = {
        f"procrl/conf/{p.relative_to(CONF_DIR).as_posix()}" for p in CONF_DIR.rglob("*.yaml")
    }
    assert len(configs) > 25 and configs <= names, sorted(configs - names)


@pytest.mark.slow
def test_an_installed_procrl_trains_and_evaluates_from_any_directory(wheel, tmp_path):
    # a fresh environment that gets its own procrl and sees the dependencies of the one
    # running the tests (a virtualenv or the system's): their site-packages are added
    # after its own, so the wheel's procrl comes first
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)  # the running pip installs into it (--python)
    python = env_dir / "bin" / "python"
    own = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    running = [  # a venv's own, then whatever it sees beyond it (--system-site-packages)
        p
        for p in dict.fromkeys([*site.getsitepackages(), *sys.path])
        if Path(p).name in ("site-packages", "dist-packages") and Path(p).is_dir()
    ]
    (Path(own) / "running_env.pth").write_text(
        "".join(f"import site; site.addsitedir({p!r})\n" for p in running)
    )
    install = [sys.executable, "-m", "pip", "--python", str(python), "install", "-q"]
    install += ["--no-deps", "--force-reinstall"]
    subprocess.run([*install, str(wheel)], check=True, timeout=300)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = subprocess.run(
        [str(python), "-c", "import procrl.files as f; print(f.CONF_DIR)"],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert where.startswith(str(env_dir)), where  # the installed copy, not the checkout
    run_dir = elsewhere / "run"
    trained = subprocess.run(
        [str(python), "-m", "procrl.train", "debug=smoke", f"hydra.run.dir={run_dir}"],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert trained.returncode == 0, trained.stderr
    assert (run_dir / METRICS_FILE).is_file() and (run_dir / CONFIG_FILE).is_file()
    evaluated = subprocess.run(  # the console script, as python -m procrl.evaluate
        [str(env_dir / "bin" / "procrl-evaluate"), f"run={run_dir}", *NO_BASELINES],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert evaluated.returncode == 0, evaluated.stderr
    assert "| procrl |" in evaluated.stdout
