#!/usr/bin/env bash
# The GPU measurements for a lent device machine (the device tool runs this from the repository
# root; $OUT comes back). That machine reaches no registry, so it cannot build: build here, strip
# the binary under the carry limit (`cargo build --release && mkdir -p target/device && strip -o
# target/device/sulcus target/release/sulcus`, about 13 MB) and carry `target/device/sulcus`.
#
# Parts, named as arguments (default: jv and paper, in this order):
#   jv     adapters, then `sulcus bench` on the GPU alone at n = 32, 64, 120 (about 5.2M free dofs
#          at 120, issue 4's J·v target size; its last two columns time multigrid's first
#          Galerkin level formed on the device and on the host), and the quick start on the GPU
#          and the CPU;
#   paper  issue 7's scene at the paper's resolution: ellipsoid-radial-07 at n = 64 (260,757 nodes,
#          about 780k unknowns) on the GPU under multigrid with Galerkin levels (the defaults) and
#          self-contact on (without it the first fold's walls pass through each other from n = 24
#          on and the folding step does not converge), capped at PAPER_CAP seconds (default 420)
#          so that both parts fit the device tool's ten minutes per call (`--max-wall`, then
#          summary.json's phase_seconds say where the time went, energy.csv's phase columns
#          step by step); its progress lines show how far it got. Device CG and its V-cycle hold the contact pairs, so the solves
#          stay on the device through the folds. With the cortex relaxed on rejected trials
#          (`solver.relax_cortex`), as the CPU run that first got through the snap-through at
#          this resolution (BENCHMARKS.md, twenty-fifth cut).
#   contact32  the same scene with contact at n = 32, whole, capped at CONTACT_CAP seconds
#          (default 300): 740 s on this project's 2-core CPU machine (BENCHMARKS.md), so a
#          complete scene to set against it. Not in the default parts; give it its own call.
set -euo pipefail
OUT=${OUT:-runs/device}
mkdir -p "$OUT"
sulcus=./target/device/sulcus
parts=("$@")
[ ${#parts[@]} -eq 0 ] && parts=(jv paper)
for part in "${parts[@]}"; do
    case "$part" in
    jv)
        "$sulcus" info | tee "$OUT/info.txt"
        "$sulcus" bench --backend gpu --sizes 32,64,120 --out "$OUT" | tee "$OUT/bench.txt"
        for b in gpu cpu; do
            "$sulcus" run cases/quickstart.toml --backend "$b" --out "$OUT/quickstart-$b" 2>&1 | tail -1
        done
        ;;
    paper)
        # --max-wall stops it at a Newton checkpoint a minute before the cap, with summary.json
        # written (phase_seconds: where the time went); timeout is the backstop.
        cap=${PAPER_CAP:-420}
        timeout "$cap" "$sulcus" run cases/ellipsoid-radial-07.toml --backend gpu \
            --set mesh.n=64 --set mechanics.contact.enabled=true --set solver.relax_cortex=true \
            --set output.checkpoint_newton_every=5 --max-wall $((cap - 60)) \
            --out "$OUT/ellipsoid-radial-07-n64" > "$OUT/ellipsoid-radial-07-n64.log" 2>&1 ||
            echo "ellipsoid-radial-07 n = 64: exit status $? (1: stopped at --max-wall, or failed; 124: at the $cap s backstop)"
        tail -3 "$OUT/ellipsoid-radial-07-n64.log"
        grep -A7 '"phase_seconds"' "$OUT/ellipsoid-radial-07-n64/summary.json" || true
        # Each step's iterations and its wall time by phase (energy.csv).
        csv="$OUT/ellipsoid-radial-07-n64/energy.csv"
        if [ -f "$csv" ]; then
            awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) col[$i] = i }
                { printf "%s %s %s %s %s %s %s %s %s %s\n", $col["step"], $col["t"],
                  $col["newton_iterations"], $col["krylov_iterations"], $col["wall_seconds"],
                  $col["transport_seconds"], $col["preconditioner_setup_seconds"],
                  $col["krylov_seconds"], $col["line_search_seconds"], $col["other_seconds"] }' "$csv"
        fi
        ;;
    contact32)
        timeout "${CONTACT_CAP:-300}" "$sulcus" run cases/ellipsoid-radial-07.toml --backend gpu \
            --set mesh.n=32 --set mechanics.contact.enabled=true --out "$OUT/ellipsoid-radial-07-n32" \
            > "$OUT/ellipsoid-radial-07-n32.log" 2>&1 ||
            echo "ellipsoid-radial-07 n = 32 with contact: stopped at the ${CONTACT_CAP:-300} s cap"
        tail -3 "$OUT/ellipsoid-radial-07-n32.log"
        ;;
    *)
        echo "device-bench.sh: unknown part '$part' (jv, paper, contact32)" >&2
        exit 2
        ;;
    esac
done
