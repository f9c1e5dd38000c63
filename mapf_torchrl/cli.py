"""Shared command-line plumbing for the Hydra entry points: config dir, run dir, clean errors."""

from __future__ import annotations

import sys
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf

from .utils import fail


def _config_dir() -> Path:
    packaged = Path(__file__).parent / "conf"  # a wheel install ships conf/ inside the package
    return packaged if packaged.is_dir() else Path(__file__).resolve().parent.parent / "conf"


CONFIG_DIR = _config_dir()
_HYDRA_FLAGS = ("-m", "--multirun", "--help", "-h", "--hydra-help", "--cfg", "-c", "--info", "-i", "--shell-completion")


def run_dir_of(cfg) -> Path:
    """The directory a run writes into: ``resume``'s dir when resuming, else Hydra's output dir."""
    return Path(cfg.resume) if cfg.get("resume") else Path(HydraConfig.get().runtime.output_dir)


def check_overrides(config_name: str, argv: list[str]) -> None:
    """Compose the config once before Hydra runs, so a bad override is one line on stderr.

    Skipped for multirun and Hydra's own flags, whose sweeps Hydra itself parses.
    """
    if any(a in _HYDRA_FLAGS or a.startswith(("--", "hydra.", "hydra/")) for a in argv):
        return
    try:
        with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
            OmegaConf.to_container(compose(config_name, overrides=argv), resolve=True)
    except Exception as err:  # Hydra/OmegaConf raise many types; all are user mistakes here
        message = " ".join(str(err).split("\n")[0].split())
        fail(f"bad configuration {' '.join(argv) or '(defaults)'}: {message}")


def hydra_main_with_clean_errors(hydra_main, config_name: str) -> None:
    """Run a ``@hydra.main`` function; user mistakes end as one ``error:`` line and exit code 2."""
    check_overrides(config_name, sys.argv[1:])
    try:
        hydra_main()
    except ValueError as err:
        fail(str(err))
