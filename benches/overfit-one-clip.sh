#!/usr/bin/env bash
# Can the network fit its own training data? The shipped model, network alone (no guidance, no
# refinement, no orientation term), on one training clip before and after fine-tuning on that
# clip alone; then the same on 200 training clips against the validation split. Prints the
# `mean` rows (SIP°, angle°, JPE cm, …) that docs/experiments.md ("Why the network alone is weak")
# quotes. Needs ../shared/motion; trains on 2 threads for about 7 minutes.
#
#   benches/overfit-one-clip.sh [CLIP]     (a manifest path, default cmu/asfamc/02/02_06.amc.gz)
set -euo pipefail
cd "$(dirname "$0")/.."
clip=${1:-cmu/asfamc/02/02_06.amc.gz}
motion=$(cd ../shared/motion && pwd)
bin=target/release/ultrapose
cargo build --release --quiet
work=$(mktemp -d)
# a manifest of that clip alone (and its subject's skeleton), paths made absolute
python3 - "$motion" "$clip" "$work/manifest.csv" <<'PY'
import csv, os, sys
motion, clip, out = sys.argv[1:]
rows = list(csv.DictReader(open(os.path.join(motion, "manifest.csv"))))
subject_dir = os.path.dirname(clip)
keep = [r for r in rows if r["file"] == clip
        or (r["suggested_split"] == "skeleton" and os.path.dirname(r["file"]) == subject_dir)]
assert any(r["file"] == clip and r["suggested_split"] == "train" for r in keep), f"{clip}: not a training clip"
w = csv.DictWriter(open(out, "w", newline=""), fieldnames=rows[0].keys())
w.writeheader()
for r in keep:
    w.writerow({**r, "file": os.path.join(motion, r["file"])})
PY
"$bin" corpus build --manifest "$work/manifest.csv" --split train -o "$work/one.safetensors" >&2
alone=(--lambda 0 --refine-steps 0 --orientation-weight 0)
row() { "$bin" eval "$@" 2>/dev/null | grep '^mean'; }
echo "shipped, $clip:            $(row --corpus "$work/one.safetensors" "${alone[@]}")"
echo "shipped, same, DDPM-50:    $(row --corpus "$work/one.safetensors" "${alone[@]}" --sampler ddpm --steps 50)"
# 200 steps from the shipped model, then 200 more from that checkpoint (its optimizer state too)
from=assets/models/udp-compact
for epochs in 5 10; do
    "$bin" train --resume "$from" --corpus "$work/one.safetensors" -o "$work/model" \
        --epochs "$epochs" --steps-per-epoch 40 --batch 32 --lr 3e-4 >&2
    from=$work/model
    echo "after $((epochs * 40)) steps on it:      $(row --model "$work/model" --corpus "$work/one.safetensors" "${alone[@]}")"
done
[ -f data/train.corpus.safetensors ] || "$bin" corpus build --split train -o data/train.corpus.safetensors >&2
echo "shipped, 200 training clips: $(row --corpus data/train.corpus.safetensors --limit 200 "${alone[@]}")"
echo "  full pipeline:             $(row --corpus data/train.corpus.safetensors --limit 200)"
echo "shipped, validation split:   $(row --corpus data/validation.corpus.safetensors "${alone[@]}")"
