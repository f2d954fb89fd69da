#!/usr/bin/env bash
# Regenerates docs/figures/: a 20 s lockstep demo of each controller, analysed by
# `quartet analyze`; the PNGs are palette-quantised with pngquant when it is installed.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build -q --release -p quartet
work=target/docs-figures
rm -rf "$work"  # its recordings and analyses are made anew (recordings are never overwritten)
mkdir -p "$work" docs/figures
for c in psd psd-projection gpc gpc-incremental; do
  # Plain PSD may end in a safe-stop (the drives fight and heat up): the figures show it.
  ./target/release/quartet demo --lockstep --duration 20 --controller "$c" --record "$work/$c.mcap" 2>"$work/$c.log" ||
    echo "$c: $(tail -n 1 "$work/$c.log")"
  ./target/release/quartet analyze "$work/$c.mcap" --out "$work/$c" >/dev/null
  mkdir -p "docs/figures/$c"
  rm -f "docs/figures/$c"/*.png
  for f in torques currents unproductive path reference error error_axes; do
    # The unproductive part is drawn for a PSD run only (the GPC's DEMUX has none).
    [ -f "$work/$c/$f.png" ] && cp "$work/$c/$f.png" "docs/figures/$c/"
  done
  cp "$work/$c/metrics.json" "docs/figures/$c/metrics.json"
done
./target/release/quartet analyze "$work/psd-projection.mcap" "$work/gpc.mcap" --out "$work/cmp" >/dev/null
cp "$work/cmp/comparison.png" docs/figures/comparison-psd-projection-gpc.png
if command -v pngquant >/dev/null; then
  find docs/figures -name '*.png' -exec pngquant --force --skip-if-larger --quality 60-90 --ext .png {} \;
fi
du -sh docs/figures
