"""The README's screenshots of the review report, rendered by headless Chromium (the tests'
driver, tests/python/chromium.py): the plots, the heat maps and the player of the built-in
character's report, with the demo's edit.

    python docs/report/screenshots.py REPORT.html [--out docs/report]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "python"))
from chromium import Chromium  # noqa: E402

SECTIONS = {"plots.png": "#errors", "confidence.png": "#confidence", "heat_maps.png": "#heat-maps", "player.png": "#player-section"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("report")
    ap.add_argument("--out", default=str(Path(__file__).parent))
    ap.add_argument("--frame", type=int, default=120, help="the frame the player shows")
    args = ap.parse_args()
    browser = Chromium(width=1240, height=1000)
    try:
        browser.open(Path(args.report).resolve().as_uri())
        while not browser.evaluate("!!(window.skelcachePlayer && window.skelcachePlayer.ready)"):
            time.sleep(0.1)
        errors = browser.console_errors()
        if errors:
            raise SystemExit(f"the page reported errors: {errors}")
        browser.evaluate(f"window.skelcachePlayer.setFrame({args.frame})")
        for name, selector in SECTIONS.items():
            target = Path(args.out) / name
            target.write_bytes(browser.screenshot(selector))
            print(target)
    finally:
        browser.close()


if __name__ == "__main__":
    main()
