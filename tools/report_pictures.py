"""Write docs/img/report.png and docs/img/report_spatial.png: the report page in Chromium.

    python tools/report_pictures.py

`allocator report` on paper_omx4 and dual_panda_box (their own rates) into a temporary
folder, each page opened in headless Chromium through Selenium: the top of the paper's page
(capability, utilisation, certificates), and the spatial team at K1's worst instant.
Needs Debian's chromium and chromium-driver.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from selenium import webdriver
from selenium.webdriver.chrome.service import Service

from allocator.cli import main as allocator

ROOT = Path(__file__).resolve().parent.parent
IMG = ROOT / "docs" / "img"


def _driver(width: int, height: int) -> webdriver.Chrome:
    opts = webdriver.ChromeOptions()
    opts.binary_location = "/usr/bin/chromium"
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu",
                 f"--window-size={width},{height}"):
        opts.add_argument(flag)
    return webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=opts)


def _page(name: str, out: Path) -> Path:
    assert allocator(["report", str(ROOT / "problems" / f"{name}.toml"), "--out", str(out)]) == 0
    return out / "report.html"


def main() -> None:
    """Both pictures, from fresh pages."""
    with tempfile.TemporaryDirectory() as tmp:
        plane = _page("paper_omx4", Path(tmp) / "plane")
        space = _page("dual_panda_box", Path(tmp) / "space")
        driver = _driver(1200, 1250)
        try:
            driver.get(plane.as_uri())
            time.sleep(3)
            driver.save_screenshot(str(IMG / "report.png"))
            driver.get(space.as_uri())
            time.sleep(3)
            team = driver.find_element("id", "team")
            driver.execute_script("arguments[0].scrollIntoView()", team)
            time.sleep(1)
            team.screenshot(str(IMG / "report_spatial.png"))
        finally:
            driver.quit()
    print(f"wrote {IMG / 'report.png'}, {IMG / 'report_spatial.png'}")


if __name__ == "__main__":
    main()
