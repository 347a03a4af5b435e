#!/usr/bin/env bash
# The GPU measurement for a lent device machine (the device tool runs this from the repository
# root; $OUT comes back). That machine reaches no registry, so it cannot build: build here, strip
# the binary under the carry limit (`cargo build --release && mkdir -p target/device && strip -o
# target/device/sulcus target/release/sulcus`, about 13 MB) and carry `target/device/sulcus`. It lists the adapters, runs
# `sulcus bench` on the GPU alone at three mesh sizes up to n = 120 (about 5.2M free dofs, issue
# 4's J·v target size), the quick start on the GPU and the CPU, and issue 7's scene:
# ellipsoid-radial-07 on the GPU under multigrid at the case's mesh and at n = 32 (each capped
# at four minutes, so one call fits the device tool's ten).
set -euo pipefail
OUT=${OUT:-runs/device}
mkdir -p "$OUT"
sulcus=./target/device/sulcus
"$sulcus" info | tee "$OUT/info.txt"
"$sulcus" bench --backend gpu --sizes 32,64,120 --out "$OUT" | tee "$OUT/bench.txt"
for b in gpu cpu; do
    "$sulcus" run cases/quickstart.toml --backend "$b" --out "$OUT/quickstart-$b" 2>&1 | tail -1
done
for n in 16 32; do
    timeout 240 "$sulcus" run cases/ellipsoid-radial-07.toml --backend gpu --set mesh.n=$n \
        --set 'solver.preconditioner="multigrid"' --out "$OUT/ellipsoid-radial-07-n$n" 2>&1 |
        tail -1 || echo "ellipsoid-radial-07 n = $n: stopped at the four-minute cap"
done
