#!/usr/bin/python3
"""Issue 14's model of time and memory per rank for the MUMPS path, fitted to measured figures and
projected to 64 and 1,024 ranks for 10^7 and 10^8 samples (docs/scale_out.md says how to read it).

Input: Google Benchmark JSON of bench/mumps_benchmark's BM_RoundPieces, one file per rank count
(MUMPS) plus CHOLMOD's, and the peak resident memory of each rank at the largest n:
  scripts/scale_out_model.py --mumps 1:mumps_r1.json --mumps 2:mumps_r2.json \
      --cholmod cholmod_t1.json --peaks 1:6649260 --peaks 2:2517488,4952992 \
      --plot docs/img/scale_out_model.png
Prints the fitted laws, the measured strong and weak scaling, and the projection (markdown).

The model (2-D samples, a compact kernel with a fixed number of neighbours, nested dissection):
  - fill     nnz(L) = a n log2 n           (fitted: a);
  - work     flops  = b n^beta             (fitted: b, beta; theory 1.5);
  - top separator s0 = c sqrt(n) rows       (c from the largest front, when the benchmark gives it);
  - factorisation on R ranks:  flops / (R rate E_local(R)) + volume(n, R) / bandwidth
      rate: one rank's measured flop rate at the largest n; E_local: 1 on a cluster (each rank its
      own cores and memory bandwidth; this 2-core VM's two ranks share them, which the measured
      2-rank efficiency shows);
      volume per rank: the contribution blocks of the fronts above the level where every rank has
      its own subtree, sum over levels l < log2 R of 2^l s_l^2 / R with s_l = s0 2^(-l/2):
      s0^2 log2(R) / R doubles;
  - probe solve (64 columns): 4 nnz(L) 64 flops at the measured solve rate, divided by R;
  - memory per worker rank: 8 nnz(L) / R bytes plus MUMPS's overhead (fitted from the measured
    peak); rank 0 adds what it alone holds today: K (12 bytes per stored entry, in its copies), the
    data and every per-sample vector (fitted: rank 0's peak minus a worker's).
"""
import argparse
import json
import math
import sys


def load(path):
    with open(path) as f:
        data = json.load(f)
    rows = {}
    for b in data["benchmarks"]:
        if "n" not in b:
            continue
        rows[int(b["n"])] = b
    return rows


def fit_power(xs, ys):
    lx = [math.log(x) for x in xs]
    ly = [math.log(y) for y in ys]
    mx, my = sum(lx) / len(lx), sum(ly) / len(ly)
    beta = sum((a - mx) * (b - my) for a, b in zip(lx, ly)) / sum((a - mx) ** 2 for a in lx)
    return math.exp(my - beta * mx), beta


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--mumps", action="append", required=True, help="RANKS:benchmark.json")
    parser.add_argument("--cholmod", help="CHOLMOD benchmark JSON (one process)")
    parser.add_argument("--peaks", action="append", default=[],
                        help="RANKS:KB[,KB...] peak resident memory per rank at the largest n")
    parser.add_argument("--bandwidth", type=float, default=5e9,
                        help="bytes/s per rank on the cluster's network (default 5e9)")
    parser.add_argument("--rate-at", type=int,
                        help="n whose one-rank run sets the flop rates (default: the largest)")
    parser.add_argument("--probe-blocks", type=int, default=4,
                        help="64-column probe blocks of the probed diagonal per round (default 4: "
                             "about 230 colours at 50 neighbours, whatever n)")
    parser.add_argument("--plot", help="PNG to draw")
    args = parser.parse_args()

    runs = {}
    for spec in args.mumps:
        ranks, path = spec.split(":", 1)
        runs[int(ranks)] = load(path)
    peaks = {}
    for spec in args.peaks:
        ranks, values = spec.split(":", 1)
        peaks[int(ranks)] = sorted(int(v) * 1024 for v in values.split(","))
    one = runs[min(runs)]
    ns = sorted(one)
    nnz = [one[n]["nnz_L"] for n in ns]
    flops = [one[n]["flops"] for n in ns]
    a = sum(z / (n * math.log2(n)) for z, n in zip(nnz, ns)) / len(ns)
    b, beta = fit_power(ns, flops)
    _, fill_exponent = fit_power(ns, nnz)
    largest = ns[-1]
    at = args.rate_at or largest
    rate = one[at]["flops"] / one[at]["factor_s"]
    solve_rate = 4.0 * one[at]["nnz_L"] * 64 / one[at]["solve64_s"]
    print("## Fitted on one rank (MUMPS)")
    print(f"- fill: nnz(L) = {a:.2f} n log2 n (a power law gives n^{fill_exponent:.3f})")
    print(f"- work: flops = {b:.3g} n^{beta:.3f}")
    print(f"- factorisation rate {rate / 1e9:.2f} Gflop/s, probe-solve rate "
          f"{solve_rate / 1e9:.2f} Gflop/s (n = {at:,})")

    print("\n## Measured scaling")
    print("| n | ranks | analysis s | factorisation s | 64-probe solve s | probed diagonal s |"
          " strong-scaling efficiency (factorisation) |")
    print("|---|---|---|---|---|---|---|")
    for n in ns:
        for r in sorted(runs):
            row = runs[r].get(n)
            if row is None:
                continue
            base = runs[min(runs)].get(n)
            eff = base["factor_s"] / (r * row["factor_s"]) if base else float("nan")
            print(f"| {n:,} | {r} | {row['analysis_s']:.1f} | {row['factor_s']:.2f} | "
                  f"{row['solve64_s']:.2f} | {row['diagonal_s']:.2f} | {eff:.2f} |")
    if len(runs) > 1:
        r2 = max(runs)
        print("\nWeak scaling (n per rank fixed), factorisation seconds:")
        for n in ns:
            if n * r2 in runs[r2]:
                t1, t2 = one[n]["factor_s"], runs[r2][n * r2]["factor_s"]
                work = runs[r2][n * r2]["flops"] / one[n]["flops"]
                print(f"- {n:,} on 1 rank: {t1:.2f} s; {n * r2:,} on {r2} ranks: {t2:.2f} s "
                      f"(work x{work:.2f}, so ideal {t1 * work / r2:.2f} s)")

    # Memory: worker peak = overhead * 8 nnz(L) / R; rank 0 = worker + what it holds alone.
    overhead, rank0_extra = None, None
    if peaks:
        r = max(peaks)
        per_rank = peaks[r]
        z = one[largest]["nnz_L"]
        overhead = per_rank[0] / (8.0 * z / r) if r > 1 else per_rank[0] / (8.0 * z)
        if r > 1:
            rank0_extra = per_rank[-1] - per_rank[0]
        print(f"\nMemory at n = {largest:,} on {r} ranks: "
              + ", ".join(f"{p / 2**30:.2f} GiB" for p in per_rank)
              + f"; a worker holds {overhead:.2f} x its share of the factor"
              + (f", rank 0 {rank0_extra / 2**30:.2f} GiB more (K, data, per-sample vectors)"
                 if rank0_extra is not None else ""))

    print("\n## Projection (assumptions in the script's docstring and docs/scale_out.md)")
    print("| n | ranks | nnz(L) | flops | factorisation s | of which communication s |"
          " 64-probe solve s | one flip round s | worker memory GiB | rank 0 memory GiB |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    projections = []
    c = None
    if "largest_front" in one[largest] and one[largest]["largest_front"] > 0:
        c = one[largest]["largest_front"] / math.sqrt(largest)
    for n, r in [(largest, 2), (10**7, 64), (10**7, 1024), (10**8, 64), (10**8, 1024)]:
        z = a * n * math.log2(n)
        f = b * n ** beta
        compute = f / (r * rate)
        comm = 0.0
        if c is not None and r > 1:
            s0 = c * math.sqrt(n)
            comm = 8.0 * s0 * s0 * math.log2(r) / r / args.bandwidth
        solve = 4.0 * z * 64 / (r * solve_rate)
        worker = overhead * 8.0 * z / r if overhead else float("nan")
        rank0 = worker + (rank0_extra * n / largest if rank0_extra is not None else float("nan"))
        round_s = compute + comm + args.probe_blocks * solve
        projections.append((n, r, compute + comm, solve, worker, rank0))
        print(f"| {n:.0e} | {r} | {z:.3g} | {f:.3g} | {compute + comm:.3g} | {comm:.3g} | "
              f"{solve:.3g} | {round_s:.3g} | {worker / 2**30:.3g} | {rank0 / 2**30:.3g} |")

    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
        for r in sorted(runs):
            xs = sorted(runs[r])
            axes[0].loglog(xs, [runs[r][n]["factor_s"] for n in xs], "o-",
                           label=f"MUMPS factorisation, {r} rank(s)")
            axes[0].loglog(xs, [runs[r][n]["solve64_s"] for n in xs], "s--",
                           label=f"MUMPS 64-probe solve, {r} rank(s)")
        if args.cholmod:
            ch = load(args.cholmod)
            xs = sorted(ch)
            axes[0].loglog(xs, [ch[n]["factor_s"] for n in xs], "k^-", label="CHOLMOD factorisation")
        xs = [n for n in ns]
        axes[0].loglog(xs, [b * n ** beta / rate for n in xs], ":", color="gray",
                       label=f"model: flops n^{beta:.2f} / one rank's rate")
        axes[0].set_xlabel("samples n (2-D, about 50 neighbours)")
        axes[0].set_ylabel("seconds")
        axes[0].set_title("Measured on this 2-core VM")
        axes[0].legend(fontsize=7)
        labels = [f"{n:.0e}\n{r} ranks" for n, r, *_ in projections]
        x = range(len(projections))
        axes[1].bar([i - 0.2 for i in x], [p[2] for p in projections], 0.4, label="factorisation s")
        axes[1].bar([i + 0.2 for i in x], [p[4] / 2**30 for p in projections], 0.4,
                    label="worker memory GiB")
        axes[1].set_yscale("log")
        axes[1].set_xticks(list(x))
        axes[1].set_xticklabels(labels, fontsize=8)
        axes[1].set_title("Projected (model fitted to the left)")
        axes[1].legend(fontsize=8)
        fig.tight_layout()
        tmp = args.plot + ".tmp.png"
        fig.savefig(tmp, dpi=110)
        import os
        os.replace(tmp, args.plot)
        print(f"\nwrote {args.plot}")


if __name__ == "__main__":
    sys.exit(main())
