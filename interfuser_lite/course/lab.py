"""The JupyterLab that `make lab` starts: offline, with no news or update pop-up.

JupyterLab 4 asks on its first start "Would you like to get notified about official Jupyter news?"
in a toast that covers the end of a cell's output. The server flags `--LabApp.news_url=` and
`--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate` stop the requests but not that
question: the page asks while its `@jupyterlab/apputils-extension:notification` setting `fetchNews`
is "none" (the default). `write_overrides` sets it to "false" (Never) and `checkForUpdates` to
false in `overrides.json` of the environment's application settings
(`<sys.prefix>/share/jupyter/lab/settings`, the folder JupyterLab reads them from: LabApp's
`app_settings_dir`), keeping any other overrides found there. The learner can still turn news on in
Settings > Notifications: an override only changes the default.

Run as `python -m interfuser_lite.course.lab [--settings-dir DIR]` (the Makefile's lab target);
the browser tests (tests/test_browser.py) start JupyterLab with the same overrides and flags.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from interfuser_lite import atomic

NOTIFICATION_PLUGIN = "@jupyterlab/apputils-extension:notification"
OVERRIDES = {NOTIFICATION_PLUGIN: {"fetchNews": "false", "checkForUpdates": False}}
# The server side of the same: no update check, no news feed (the course runs offline).
SERVER_FLAGS = ("--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate", "--LabApp.news_url=")


def settings_dir(prefix: str | Path = sys.prefix) -> Path:
    """The application settings folder of the environment at `prefix` (LabApp's default app_settings_dir)."""
    return Path(prefix) / "share" / "jupyter" / "lab" / "settings"


def write_overrides(folder: str | Path | None = None) -> Path:
    """Merge OVERRIDES into `folder`/overrides.json (default: this environment's settings_dir());
    other plugins' and other keys' overrides stay. Returns the file's path."""
    path = Path(folder if folder is not None else settings_dir()) / "overrides.json"
    current: dict = {}
    if path.exists():
        try:
            current = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"{path} is not valid JSON ({err}); fix or delete it, then run this again") from None
    for plugin, values in OVERRIDES.items():
        current.setdefault(plugin, {}).update(values)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_text(path, json.dumps(current, indent=2, sort_keys=True) + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m interfuser_lite.course.lab",
                                     description="switch JupyterLab's news and update checks off (overrides.json)")
    parser.add_argument("--settings-dir", default=None,
                        help=f"JupyterLab's application settings folder (default {settings_dir()})")
    args = parser.parse_args(argv)
    print(f"JupyterLab news and update checks off: {write_overrides(args.settings_dir)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
