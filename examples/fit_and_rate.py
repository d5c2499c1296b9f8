"""From a dataset to a plotted, rated fit with the Python module (`pip install .` first).

    python examples/fit_and_rate.py [DATASET] [TRIAL]

Loads the dataset, fits one trial (files in fits/<dataset>/, as `occufit fit`), prints the
fitted parameters with their 95 % intervals and identifiability, simulates the fitted model
under the trial's own pulse, rates the fitted against the measured traces (ISO/TS 18571) and,
when matplotlib is installed, plots them to fit_<TRIAL>.png.
"""
import sys

import numpy as np

import occufit

dataset = sys.argv[1] if len(sys.argv) > 1 else "volunteer_data/seriesA-braking12-mismatched"
ds = occufit.load_dataset(dataset)
trial = ds[sys.argv[2] if len(sys.argv) > 2 else 0]
print(f"{ds.name}: {len(ds)} trials, {ds.maneuver}; fitting {trial.id}")

res = occufit.fit(ds, trials=[trial.id], seed=0)
f = res[trial.id]
print(f"cost {f.cost:.4f}, reaction time {f.reaction_time_s:.3f} s")
for name, value in f.parameters.items():
    lo, hi = f.intervals[name]
    mark = "identified" if f.identifiability[name]["identified"] else "not identified"
    print(f"  {name:<18} {value:10.4f}   95 % [{lo:.4f}, {hi:.4f}]  {mark}")

# The fitted model under the trial's pulse (the acceleration of the fit's plane).
accel = {"accel_x_mps2": trial.accel_x_mps2} if f.plane == "sagittal" else {"accel_y_mps2": trial.accel_y_mps2}
sim = occufit.simulate(f.model, trial.time_s, **accel)

# Rate each channel over the fit window, missing samples left out: the same numbers as
# f.ratings (which `occufit report` shows).
window = (trial.time_s >= f.onset_s - 1e-9) & (trial.time_s <= f.onset_s + f.window_s + 1e-9)
for channel, measured in trial.angles.items():
    if channel not in sim:
        continue
    ok = window & ~np.isnan(measured)
    r = occufit.rate((trial.time_s[ok], measured[ok]), (trial.time_s[ok], sim[channel][ok]))
    print(f"  {channel}: ISO/TS 18571 {r['overall']:.3f} ({r['grade']}); report: {f.ratings[channel]['overall']:.3f}")

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError:
    print("matplotlib is not installed: no plot")
    sys.exit(0)

channels = [c for c in trial.angles if c in sim]
fig, axes = plt.subplots(len(channels), 1, sharex=True, figsize=(7, 2.6 * len(channels)))
for ax, channel in zip(np.atleast_1d(axes), channels):
    ax.plot(trial.time_s - f.onset_s, trial.angles[channel], "k.", ms=2, label="measured")
    ax.plot(sim["time_s"] - f.onset_s, sim[channel], "r-", label=f"fitted ({f.ratings[channel]['overall']:.2f})")
    ax.axvspan(0, f.window_s, color="0.92", zorder=0)
    ax.set_ylabel(channel)
    ax.legend(loc="best")
ax.set_xlabel("time from onset, s")
fig.suptitle(f"{trial.id}: cost {f.cost:.3f}, Tr {f.reaction_time_s:.3f} s")
fig.tight_layout()
fig.savefig(f"fit_{trial.id}.png", dpi=120)
print(f"plot: fit_{trial.id}.png")
