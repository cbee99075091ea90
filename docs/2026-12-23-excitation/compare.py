# ruff: noqa  (scratch script of docs/2026-12-23-excitation.md, kept as run: python compare.py RESULTS_DIR against /tmp/fresh)
import json, sys

new = sys.argv[1]  # results dir


def tix(p):
    return {(r["controller"], r["horizon"]): r for r in json.load(open(p))["table_ix"]}


b, a = tix("/tmp/fresh/results/evaluate/track/metrics.json"), tix(f"{new}/evaluate/track/metrics.json")
cells = ["p2p", "lateral", "yaw", "vx", "vy", "yaw_rate"]
print(
    "| run | controller | N | "
    + " | ".join(f"mean {c}" for c in cells)
    + " | max p2p | max vx | max vy | max yaw rate | steer rate RMS mean/max | steer HF mean/max | pedal rate RMS mean/max | pedal HF mean/max | completed |"
)
print("|" + "---|" * (3 + 6 + 4 + 5))
for key in [("ddk", "30|30"), ("ddk", "40|40"), ("ltv", "30|30"), ("ltv", "40|40"), ("ddk_latent_pose", "30|30"), ("ddk_latent_pose", "40|40")]:
    for name, t in (("before", b), ("after", a)):
        r = t.get(key)
        if r is None:
            continue
        s = r["smoothness"]
        print(
            f"| {name} | {key[0]} | {key[1].split('|')[0]} | "
            + " | ".join(f"{r['mean'][c]:.4f}" for c in cells)
            + " | "
            + " | ".join(f"{r['max'][c]:.3f}" for c in ("p2p", "vx", "vy", "yaw_rate"))
            + f" | {s['mean']['steer_rate_rms']:.1f} / {s['max']['steer_rate_rms']:.1f} | {s['mean']['steer_hf']:.3f} / {s['max']['steer_hf']:.3f}"
            + f" | {s['mean']['pedal_rate_rms']:.2f} / {s['max']['pedal_rate_rms']:.2f} | {s['mean']['pedal_hf']:.3f} / {s['max']['pedal_hf']:.3f} | {r['completed']}/{r['references']} |"
        )


# per reference
def runs(p):
    return json.load(open(p))["runs"]


print()
rb, ra = runs("/tmp/fresh/results/evaluate/track/metrics.json"), runs(f"{new}/evaluate/track/metrics.json")
print("| controller | N | reference | run | p2p mean/max | vy mean/max | yaw rate mean/max | steer rate RMS | steer HF |")
print("|---|---|---|---|---|---|---|---|---|")
for c in ("ddk", "ltv"):
    for h in ("30|30", "40|40"):
        for ref in rb[c][h]:
            for name, R in (("before", rb), ("after", ra)):
                x = R[c][h].get(ref)
                if x is None:
                    continue
                m, M, s = x["mean"], x["max"], x["smoothness"]
                print(
                    f"| {c} | {h.split('|')[0]} | {ref} | {name} | {m['p2p']:.3f}/{M['p2p']:.3f} | {m['vy']:.3f}/{M['vy']:.3f} | {m['yaw_rate']:.3f}/{M['yaw_rate']:.3f} | {s['steer_rate_rms']:.1f} | {s['steer_hf']:.3f} |"
                )
