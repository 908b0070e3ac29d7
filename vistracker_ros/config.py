"""Finding and reading the package's configuration files.

Looked for in order: the ament index (a colcon install), ``<prefix>/share/vistracker_ros``
(a pip wheel install, which does install ``data_files``), and the source tree next to the
package (an editable install, which does not).
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import yaml

from vistracker_ros.errors import VistrackerError

__all__ = ["ConfigError", "body_model_config", "config_dir", "load_config", "stage_parameters"]

PACKAGE = "vistracker_ros"


class ConfigError(VistrackerError, ValueError):
    """A configuration file that is missing or malformed."""


def config_dir() -> Path:
    candidates = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            candidates.append(Path(get_package_share_directory(PACKAGE)) / "config")
        except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH unset (pip install)
            pass
    except ImportError:
        pass
    candidates.append(Path(sys.prefix) / "share" / PACKAGE / "config")
    candidates.append(Path(__file__).resolve().parents[1] / "config")
    for path in candidates:
        if (path / "vistracker.yaml").is_file():
            return path
    raise ConfigError("no vistracker.yaml found; looked in " + ", ".join(str(p) for p in candidates))


def load_config(path: str | Path | None = None) -> dict[str, Any]:
    """The YAML configuration as a dict (default: the installed vistracker.yaml)."""
    file = Path(path) if path is not None else config_dir() / "vistracker.yaml"
    try:
        doc = yaml.safe_load(file.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read config {file}: {exc}") from exc
    if not isinstance(doc, dict):
        raise ConfigError(f"config {file} is not a mapping")
    return doc


def body_model_config(config: dict[str, Any] | None = None) -> tuple[str, str | None]:
    """(name, model file or None) of the configuration's ``body`` section: ``model`` (anny or
    smpl) and ``model_path`` (SMPL's file, which cannot ship with the package)."""
    config = load_config() if config is None else config
    body = config.get("body") or {}
    if not isinstance(body, dict):
        raise ConfigError(f"config: body must be a mapping with model and model_path, not {body!r}")
    name, path = str(body.get("model") or "anny"), body.get("model_path") or None
    if name not in ("anny", "smpl"):
        raise ConfigError(f"config: body.model = {name!r}: use anny or smpl")
    if name == "smpl" and not path:
        raise ConfigError("config: body.model is smpl but body.model_path is empty: give your SMPL model file")
    return name, None if path is None else str(path)


def stage_parameters(name: str, config: dict[str, Any] | None = None) -> dict[str, Any]:
    """A stage's ``NAME: ros__parameters:`` section: what its node and the CLI commands that
    run the same stage start from."""
    config = load_config() if config is None else config
    section = (config.get(name) or {}).get("ros__parameters") or {}
    if not isinstance(section, dict):
        raise ConfigError(f"config: {name}.ros__parameters must be a mapping, not {section!r}")
    return dict(section)
