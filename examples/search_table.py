"""Markdown table of examples/search_failure_rate.py's JSON lines: python examples/search_table.py FILE ..."""
import json
import math
import sys


def describe(effect, th):
    if effect == "angular_misalignment":
        m = math.hypot(th["tilt_x"], th["tilt_y"])
        return f"{m * 1e3:.2f} mrad at {math.degrees(math.atan2(th['tilt_y'], th['tilt_x'])) % 180:.0f} deg"
    if effect == "groove_pressure":
        return f"{th['pressure'] / 1e5:.3f} bar"
    return f"factor {th['factor']:.3f}"


def main(paths):
    rows = [json.loads(line) for p in paths for line in open(p) if line.strip()]
    rows.sort(key=lambda r: r["case"])
    print("| case | truth | baseline chi2 / n | today: result (chi2) | in basin | CPU s | solves | "
          "search: result (chi2) | in basin | basins (truth's found) | CPU s | solves |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        e, s = r["effect"], r["search"]
        t = r.get("today") or dict(theta=s["theta"], chi2=math.nan, in_truth_basin=False, cpu_s=math.nan,
                                   bearing_solves=0)
        print(f"| {r['case']} | {describe(e, r['truth'])} | {r['baseline_chi2']:.0f} / {r['n_obs']} | "
              f"{describe(e, t['theta'])} ({t['chi2']:.1f}) | {'yes' if t['in_truth_basin'] else 'NO'} | "
              f"{t['cpu_s']:.0f} | {t['bearing_solves']} | {describe(e, s['theta'])} ({s['chi2']:.1f}) | "
              f"{'yes' if s['in_truth_basin'] else 'NO'} | {s['n_basins']} ({'yes' if s['truth_basin_found'] else 'no'}) | "
              f"{s['cpu_s']:.0f} | {s['bearing_solves']} |")
    n = len(rows)
    for m in [m for m in ("today", "search") if all(m in r for r in rows)]:
        fail = sum(not r[m]["in_truth_basin"] for r in rows)
        cpu = sorted(r[m]["cpu_s"] for r in rows)
        sol = sorted(r[m]["bearing_solves"] for r in rows)
        print(f"\n{m}: failure rate {fail}/{n}, CPU s median {cpu[n // 2]:.0f} (total {sum(cpu):.0f}), "
              f"bearing solves median {sol[n // 2]}", end="")
    print()


if __name__ == "__main__":
    main(sys.argv[1:])
