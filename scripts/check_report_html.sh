#!/usr/bin/env bash
# Looks at a report.html in a real browser (headless Chromium) and checks that it rendered:
#   scripts/check_report_html.sh REPORT.html OUT.png
# - the screenshot (1200 x 2000 CSS px) is a PNG of that size, not tiny, not one colour, and
#   painted over a fair share of its area (decoded with python3's zlib: no pip packages);
# - the DOM Chromium built holds the page's heading and as many <svg> plots as the file;
# - when the page embeds a scalogram (a data:image/png), viridis' colours cover a block of the
#   screenshot (a broken image would show none);
# - the browser logged no console message (the page has no script: any message is an error
#   Chromium raised, e.g. a refused resource).
# Exit status: 0 all good, 1 a check failed, 2 usage or a missing file, 77 no Chromium (ctest's
# SKIP_RETURN_CODE: tests/CMakeLists.txt). CHROMIUM=/path/to/browser overrides the search.
set -euo pipefail

if [[ $# -ne 2 ]]; then
  echo "usage: $0 REPORT.html OUT.png" >&2
  exit 2
fi
if [[ ! -f $1 ]]; then
  echo "check_report_html: $1: no such file" >&2
  exit 2
fi
html=$(realpath "$1")
out=$(realpath -m "$2")
mkdir -p "$(dirname "$out")"

browser=${CHROMIUM:-}
if [[ -z $browser ]]; then
  for b in chromium chromium-browser google-chrome; do
    if command -v "$b" >/dev/null; then
      browser=$(command -v "$b")
      break
    fi
  done
fi
if [[ -z $browser ]]; then
  echo "check_report_html: SKIPPED: no chromium found (apt-get install chromium;" \
    "scripts/deps.sh installs it)"
  exit 77
fi

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# --headless=new: the headless mode of the browser itself (Chromium 112+; the only one since
# 132). --no-sandbox: CI runs as root. A fresh profile: nothing from the user's, no lock.
flags=(--headless=new --no-sandbox --disable-gpu --no-first-run --no-default-browser-check
  --disable-extensions --hide-scrollbars --mute-audio --user-data-dir="$work/profile"
  --window-size=1200,2000)
rm -f "$out"
if ! timeout 120 "$browser" "${flags[@]}" --enable-logging=stderr --v=0 \
  --screenshot="$out" "file://$html" >"$work/screenshot.out" 2>"$work/console.log"; then
  echo "check_report_html: $browser failed on $html:" >&2
  tail -n 20 "$work/console.log" >&2
  exit 1
fi
if ! timeout 120 "$browser" "${flags[@]}" --dump-dom "file://$html" >"$work/dom.html" \
  2>/dev/null; then
  echo "check_report_html: $browser --dump-dom failed on $html" >&2
  exit 1
fi

python3 - "$out" "$html" "$work/dom.html" "$work/console.log" <<'PY'
import re, struct, sys, zlib

png_path, html_path, dom_path, log_path = sys.argv[1:5]
failures = []

def read_png(path):
    data = open(path, 'rb').read()
    if data[:8] != b'\x89PNG\r\n\x1a\n':
        raise ValueError('not a PNG')
    pos, idat = 8, []
    while pos + 8 <= len(data):
        n, kind = struct.unpack('>I4s', data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if kind == b'IHDR':
            w, h, depth, colour, _, _, interlace = struct.unpack('>IIBBBBB', body)
        elif kind == b'IDAT':
            idat.append(body)
        pos += 12 + n
    if depth != 8 or colour not in (2, 6) or interlace != 0:
        raise ValueError(f'unexpected PNG format: depth {depth}, colour type {colour}')
    bpp = 3 if colour == 2 else 4
    raw = zlib.decompress(b''.join(idat))
    stride, prev, rows, i = w * bpp, bytearray(w * bpp), [], 0
    for _ in range(h):
        kind, line = raw[i], bytearray(raw[i + 1:i + 1 + stride])
        i += 1 + stride
        if kind == 1:
            for x in range(bpp, stride):
                line[x] = (line[x] + line[x - bpp]) & 255
        elif kind == 2:
            line = bytearray((a + b) & 255 for a, b in zip(line, prev))
        elif kind == 3:
            for x in range(stride):
                left = line[x - bpp] if x >= bpp else 0
                line[x] = (line[x] + ((left + prev[x]) >> 1)) & 255
        elif kind == 4:
            for x in range(stride):
                a = line[x - bpp] if x >= bpp else 0
                b, c = prev[x], prev[x - bpp] if x >= bpp else 0
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[x] = (line[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(line)
        prev = line
    return w, h, bpp, rows

try:
    size = len(open(png_path, 'rb').read())
    w, h, bpp, rows = read_png(png_path)
except (OSError, ValueError, zlib.error, UnboundLocalError) as e:
    print(f'check_report_html: {png_path}: not a readable PNG screenshot: {e}')
    sys.exit(1)

if (w, h) != (1200, 2000):
    failures.append(f'screenshot is {w} x {h}, not the 1200 x 2000 window')
if size < 20000:
    failures.append(f'screenshot is only {size} bytes')

counts = {}
for line in rows:
    for x in range(0, len(line), bpp):
        px = bytes(line[x:x + 3])
        counts[px] = counts.get(px, 0) + 1
total = w * h
background, most = max(counts.items(), key=lambda kv: kv[1])
if len(counts) < 64:
    failures.append(f'only {len(counts)} distinct colours: not a rendered page')
if most > 0.97 * total:
    failures.append(f'{100 * most / total:.1f} % of the screenshot is one colour '
                    f'(#{background.hex()}): nearly blank')

html = open(html_path, encoding='utf-8').read()
dom = open(dom_path, encoding='utf-8', errors='replace').read()
heading = re.search(r'<h1>(.*?)</h1>', html)
if heading and heading.group(1) not in dom:
    failures.append(f'the DOM lacks the heading "{heading.group(1)}": the page did not load')
if dom.count('<svg') < html.count('<svg'):
    failures.append(f'the DOM has {dom.count("<svg")} <svg> elements, the file {html.count("<svg")}')

# The scalogram: viridis (the report's colour map) at 0, 0.1, ..., 1, interpolated.
if 'data:image/png;base64,' in html:
    stops = ['440154', '482475', '414487', '355f8d', '2a788e', '21918c', '22a884', '44bf70',
             '7ad151', 'bddf26', 'fde725']
    stops = [bytes.fromhex(s) for s in stops]
    palette = []
    for k in range(10):
        for u in (0.0, 0.25, 0.5, 0.75):
            palette.append(tuple(round((1 - u) * a + u * b) for a, b in zip(stops[k], stops[k + 1])))
    palette.append(tuple(stops[10]))
    def near_viridis(px):
        return any(abs(px[0] - c[0]) + abs(px[1] - c[1]) + abs(px[2] - c[2]) <= 24 for c in palette)
    painted = sum(n for px, n in counts.items() if near_viridis(px))
    if painted < 20000:
        failures.append(f'only {painted} pixels in the scalogram\'s colours: the picture did not render')

console = [l.strip() for l in open(log_path, errors='replace') if ':CONSOLE' in l]
if console:
    failures.append('console messages:\n    ' + '\n    '.join(console[:10]))

if failures:
    print(f'check_report_html: {html_path}:')
    for f in failures:
        print('  ' + f)
    sys.exit(1)
print(f'check_report_html: {html_path} renders: {w} x {h}, {len(counts)} colours, '
      f'{100 * (total - most) / total:.1f} % painted, no console messages -> {png_path}')
PY
