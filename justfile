# bedpose tasks. `just --list` shows them. Install just with `cargo install just --locked`.

# Regenerate everything from nothing: simulate the study (cached), run the six methods, report.
reproduce profile="quick":
    cargo run --locked -- reproduce --profile {{profile}}

# The test suite (the same command CI runs).
test:
    cargo test --locked

# Benchmarks against scikit-learn and PyTorch on this machine, with the ratios.
bench:
    cargo run --locked -- bench simulate
    cargo run --locked -- bench baselines
    cargo run --locked -- bench convnet

# Redraw the paper's tables and figures from the stored results (never trains).
report profile="quick":
    cargo run --locked -- report experiments/{{profile}}/*.toml --out paper-figures

# The ablation sweeps in the quick profile, each rendered as its own table and figure.
ablations:
    cargo run --locked -- run experiments/ablations/*.toml
    cargo run --locked -- report experiments/ablations/*.toml --out paper-figures/ablations
