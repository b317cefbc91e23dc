#!/usr/bin/env bash
# Regenerates the screenshots in this folder with the app itself, in a real window under Xvfb
# (needs `xvfb xauth mesa-vulkan-drivers libvulkan1`). Each run waits for the poser, saves a PNG
# of the window and quits.
set -euo pipefail
cd "$(dirname "$0")/.."
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
cargo build --release
view() { xvfb-run -a -s "-screen 0 1600x1000x24" ./target/release/ultrapose view recordings/demo.mcap "$@"; }
view --frame 240 --screenshot screenshots/main.png
view --frame 240 --layout --screenshot screenshots/layout.png
# guidance off (λ = 0): the pose's sensor distances disagree with the measured ones
view --frame 240 --lambda 0 --screenshot screenshots/violation.png
view --frame 240 --lambda 0 --pair lw-head --screenshot screenshots/pair-distance.png
view --frame 240 --lambda 0 --both-runs --joint-heatmap --screenshot screenshots/compare-runs.png
# a folder of posed recordings as a table
split=$(mktemp -d)/split && mkdir -p "$split"
cp recordings/demo.mcap "$split/demo.mcap"
./target/release/ultrapose infer recordings/demo.mcap -o "$split/demo-lambda0.mcap" --lambda 0
./target/release/ultrapose synth tests/data/motion/cmu/bvh_iclone/06/06_01.bvh.gz --noise uip -o "$split/06_01-uip.mcap"
./target/release/ultrapose infer "$split/06_01-uip.mcap" -o "$split/06_01-uip.mcap"
(cd "$split/.." && xvfb-run -a -s "-screen 0 1600x1000x24" "$OLDPWD/target/release/ultrapose" view split/demo.mcap \
    --data-dir "$OLDPWD" --folder split --screenshot "$OLDPWD/screenshots/folder-table.png")
# real partial sets (pelvis and shanks, no UWB) imported from the Xsens DOT and MTw exports
real=../shared/real
if [ -d "$real" ]; then
    tmp=$(mktemp -d)
    ./target/release/ultrapose import-sensors "$real"/xsens-dot/*.csv --calibrate n-pose -o "$tmp/dot.mcap"
    ./target/release/ultrapose import-sensors "$real"/xsens-mtw/MT_*.txt --calibrate n-pose \
        --map 00B42279=root --map 00B4227D=rk --map 00B421ED=lk --map 00B42268=skip \
        --map 00B4227C=skip --map 00B421EE=skip --map 00B421EF=skip --map 00B421E6=skip -o "$tmp/mtw.mcap"
    # run from the recordings' folder, so the window names them without a temporary path
    bin=$PWD/target/release/ultrapose shots=$PWD/screenshots
    (cd "$tmp" && xvfb-run -a -s "-screen 0 1600x1000x24" "$bin" view dot.mcap --frame 200 --screenshot "$shots/real-dot.png")
    (cd "$tmp" && xvfb-run -a -s "-screen 0 1600x1000x24" "$bin" view mtw.mcap --frame 900 --screenshot "$shots/real-mtw.png")
    # both sets at three moments each (docs/method.md, "Real sensor files"), and what physics
    # says of their poses
    sets=$PWD/docs/real-sets
    for shot in "dot 100 1.7s" "dot 252 4.2s" "dot 348 5.8s" "mtw 300 5s" "mtw 900 15s" "mtw 1400 23.3s"; do
        read -r name frame at <<< "$shot"
        (cd "$tmp" && xvfb-run -a -s "-screen 0 1600x1000x24" "$bin" view "$name.mcap" --frame "$frame" --screenshot "$sets/$name-$at.png")
    done
    for name in dot mtw; do "$bin" infer "$tmp/$name.mcap" -o "$tmp/$name-posed.mcap" > /dev/null; done
    (cd "$tmp" && "$bin" metrics dot-posed.mcap mtw-posed.mcap)
fi
