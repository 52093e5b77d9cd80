"""Headless Chromium for the report tests: a screenshot of a report, and which of its tables
overflow their box at a given window width (tests skip when Chromium is missing)."""

import json
import shutil
import subprocess
from pathlib import Path

import pytest

#: Marks each overflowing table wrapper (scrollWidth > clientWidth), and the page itself when
#: it is wider than the window; written into the DOM that --dump-dom prints.
_PROBE = """<script>
addEventListener('load', () => {
  const out = [];
  document.querySelectorAll('.table-wrap').forEach((w, i) => {
    if (w.scrollWidth > w.clientWidth + 1) {
      const cap = w.previousElementSibling && w.previousElementSibling.classList.contains('table-caption')
        ? w.previousElementSibling.textContent : '';
      out.push({index: i, caption: cap, scroll: w.scrollWidth, client: w.clientWidth});
    }
  });
  const page = document.documentElement.scrollWidth;
  const pre = document.createElement('pre');
  pre.id = 'probe';
  pre.textContent = JSON.stringify({tables: out, page: page, window: innerWidth,
                                    images: [...document.images].map(im => im.naturalWidth > 0)});
  document.body.appendChild(pre);
});
</script>"""


def chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if exe is None:
        pytest.skip("chromium is not installed (setup.sh installs it via apt when run as root)")
    return exe


def _run(args, tmp_path: Path, *, stdout=subprocess.DEVNULL) -> subprocess.CompletedProcess:
    cmd = [chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--hide-scrollbars", f"--user-data-dir={tmp_path / 'chromium-profile'}"] + list(args)
    return subprocess.run(cmd, check=True, timeout=120, stdout=stdout, stderr=subprocess.DEVNULL, text=True)


def screenshot(html: Path, png: Path, tmp_path: Path, size=(1280, 2000)):
    """The first ``size`` pixels of the rendered page, as a float array [h, w, channels]."""
    import matplotlib.image as mpimg

    _run([f"--screenshot={png}", f"--window-size={size[0]},{size[1]}", Path(html).resolve().as_uri()], tmp_path)
    return mpimg.imread(png)


def layout(html: Path, tmp_path: Path, width: int = 1280) -> dict:
    """{"tables": [overflowing table wrappers], "page": page width, "window": window width,
    "images": [each image decoded]} of ``html`` laid out at ``width`` pixels."""
    probe = tmp_path / (Path(html).stem + ".probe.html")
    probe.write_text(Path(html).read_text(encoding="utf-8").replace("</body>", _PROBE + "</body>"),
                     encoding="utf-8")
    dom = _run(["--dump-dom", "--virtual-time-budget=5000", f"--window-size={width},2000", probe.resolve().as_uri()],
               tmp_path, stdout=subprocess.PIPE).stdout
    start = dom.index('<pre id="probe">') + len('<pre id="probe">')
    return json.loads(dom[start:dom.index("</pre>", start)].replace("&quot;", '"').replace("&amp;", "&"))
