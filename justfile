# bedpose tasks. `just --list` shows them. Install just with `cargo install just --locked`.
# The long-running recipes build in release mode; `test` uses the dev profile like CI.

# Regenerate everything from nothing: simulate the study (cached), run the six methods, report.
reproduce profile="quick":
    cargo run --release --locked -- reproduce --profile {{profile}}

# The test suite (the same command CI runs).
test:
    cargo test --locked --features wgpu

# Benchmarks against scikit-learn and PyTorch on this machine, with the ratios.
bench:
    cargo run --release --locked -- bench simulate
    cargo run --release --locked -- bench baselines
    cargo run --release --locked -- bench convnet

# Redraw the paper's tables and figures from the stored results (never trains).
report profile="quick":
    cargo run --release --locked -- reproduce --profile {{profile}} --report-only

# The ablation sweeps in the quick profile, each rendered as its own table and figure.
ablations:
    cargo run --release --locked -- run experiments/ablations/*.toml
    for f in experiments/ablations/*.toml; do cargo run --release --locked -- report "$f" --out "paper-figures/ablations/$(basename "$f" .toml)"; done

# Write a Slurm submit script (bedpose-submit.sh) for the pending units of the specs: a job that
# prepares datasets and stages, then a dependent array of one task per unit. Resources: the
# `--slurm-*` flags of `bedpose plan` (e.g. just slurm --slurm-cpus 4 --slurm-partition short SPEC…).
slurm +args:
    cargo build --release --locked
    ./target/release/bedpose plan --emit slurm {{args}} > bedpose-submit.sh
    @echo "wrote bedpose-submit.sh: submit it on the cluster with bash bedpose-submit.sh"

# Fuzz the readers of outside data (pickles, NPZ files, manifests, specs) with libFuzzer on
# stable Rust: each target for `seconds`; see fuzz/README.md.
fuzz seconds="600" +targets="pickle npz manifest spec":
    bash fuzz/run {{seconds}} {{targets}}
