"""Shared command-line plumbing for the Hydra entry points: config dir, run dir, clean errors."""

from __future__ import annotations

import functools
import sys
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf

from . import config as _config  # noqa: F401  (registers the ``schema`` node that conf/config.yaml starts from)
from .utils import fail


def _config_dir() -> Path:
    packaged = Path(__file__).parent / "conf"  # a wheel install ships conf/ inside the package
    return packaged if packaged.is_dir() else Path(__file__).resolve().parent.parent / "conf"


CONFIG_DIR = _config_dir()


#: overrides short for a value inside a node: ``compile=true`` is ``compile.enabled=true`` (sweeps too).
SHORTHANDS = {"compile": "compile.enabled", "cudagraphs": "compile.cudagraphs"}


def expand_shorthands(overrides) -> list[str]:
    """``overrides`` with every :data:`SHORTHANDS` name spelled out (``compile=true,false`` → ``compile.enabled=…``)."""
    out = []
    for arg in overrides:
        name, eq, value = arg.partition("=")
        out.append(f"{SHORTHANDS[name]}={value}" if eq and name in SHORTHANDS else arg)
    return out


def compose_config(*overrides: str, config_name: str = "config"):
    """The composed config of ``python -m mapf_torchrl.train <overrides>`` (or of ``config_name``), outside Hydra's app.

    For scripts and notebooks: ``compose_config("experiment=random_10x10", "algo=iql")``.
    """
    with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name, overrides=expand_shorthands(overrides))


def training_option(name: str) -> str:
    """The override that trains on env option ``name``: its recipe ``experiment=name`` where there is one, else
    ``env=name``."""
    return f"experiment={name}" if (CONFIG_DIR / "experiment" / f"{name}.yaml").is_file() else f"env={name}"


def run_dir_of(cfg) -> Path:
    """The directory a run writes into: ``resume``'s dir when resuming, else Hydra's output dir."""
    return Path(cfg.resume) if cfg.get("resume") else Path(HydraConfig.get().runtime.output_dir)


def _is_hydra_override(arg: str) -> bool:
    return arg.lstrip("+~").startswith(("hydra.", "hydra/", "hydra="))


def check_overrides(config_name: str, argv: list[str]):
    """Compose the config once before Hydra runs, so a bad override is one line on stderr.

    Overrides of Hydra's own settings (``hydra.run.dir=…``, ``hydra/launcher=…``) are
    left to Hydra and the rest is checked. Skipped for multirun and Hydra's own flags,
    whose sweeps Hydra itself parses. Returns the composed config (``None`` if skipped).
    """
    if any(a.startswith("-") for a in argv):  # -m/--multirun, --cfg, --help, …
        return None
    task = [a for a in argv if not _is_hydra_override(a)]
    try:
        with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
            cfg = compose(config_name, overrides=task)
            OmegaConf.to_container(cfg, resolve=True)
    except Exception as err:  # Hydra/OmegaConf raise many types; all are user mistakes here
        fail(f"bad configuration {' '.join(task) or '(defaults)'}: {_one_line(err)}")
    return cfg


def _one_line(err: BaseException) -> str:
    """Hydra's message, its cause (OmegaConf's reason) and any "Available options", on one line."""
    text = str(err)
    parts = [text.split("\n")[0]]
    if err.__cause__ is not None:
        parts.append(str(err.__cause__).split("\n")[0])
    if "Available options" in text:
        options = text.split("Available options", 1)[1].split("Config search path")[0].splitlines()[1:]
        parts.append("available: " + ", ".join(o.strip() for o in options if o.strip()))
    return "; ".join(" ".join(p.split()) for p in parts if p.strip())


def clean_errors(task_function):
    """Decorate a Hydra task function (under ``@hydra.main``): a ``ValueError`` becomes one ``error:`` line.

    Hydra catches exceptions raised inside a job, prints a traceback and exits 1, so
    the conversion must happen inside the job; ``SystemExit`` passes through Hydra.
    """

    @functools.wraps(task_function)
    def wrapper(cfg):
        try:
            return task_function(cfg)
        except ValueError as err:
            fail(str(err))

    return wrapper


def hydra_main_with_clean_errors(hydra_main, config_name: str, precheck=None) -> None:
    """Run a ``@hydra.main`` function; user mistakes end as one ``error:`` line and exit code 2.

    ``precheck(cfg)`` may raise ``ValueError`` on the composed config before Hydra
    creates any output directory.
    """
    sys.argv[1:] = expand_shorthands(sys.argv[1:])
    cfg = check_overrides(config_name, sys.argv[1:])
    try:
        if precheck is not None and cfg is not None:
            precheck(cfg)
        hydra_main()
    except ValueError as err:
        fail(str(err))
