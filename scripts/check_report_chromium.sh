#!/usr/bin/env bash
# Load the report in headless Chromium: fail on console errors, uncaught exceptions, failed
# loads or images that do not render; write a screenshot (1400 px wide, first 4000 px).
#   usage: scripts/check_report_chromium.sh reports/index.html [screenshot.png]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
page=${1:?usage: $0 index.html [screenshot.png]}
shot=${2:-${page%.html}.png}
py=${PYTHON:-python3}
exec timeout -k 5 120 "$py" "$here/check_report_chromium.py" "$page" "$shot" --width 1400 --height 4000
