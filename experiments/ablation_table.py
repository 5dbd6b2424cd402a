"""The grounded-policy ablation's table (issue 21 item 7) from `experiments/grounded_ablation.sh`'s outputs.

  python experiments/ablation_table.py [R]     # R: the script's $R (default runs/ablation)

Per variant: the trainer's held-out t = 0 error (heldout.csv) at 250 / 500 / 1000 updates, the probe's
(probe.json: t = 0 error beside the mean and NN-on-proprio baselines, named-object rate, how far the
prediction moves with another image / instruction / zeroed proprio, the grounding head on panda renders),
and closed-loop pick_cube from results/<variant>/eval/report.md (and eval50/report.md where it exists),
with 95 % Wilson intervals. Variants without a probe are listed as not run.
"""
import csv, json, math, os, re, sys

R = sys.argv[1] if len(sys.argv) > 1 else "runs/ablation"
rows=[("conv","conv, no proprio, from stage 0 (600 layouts a task) — the default"),
      ("conv_proprio","conv, proprio into the motion head, from stage 0 (600)"),
      ("conv_ground40","conv, no proprio, from stage 0 on 40 layouts a task"),
      ("conv_noground","conv, no proprio, no stage 0"),
      ("vit","ViT, no proprio, no stage 0"),
      ("vit_proprio","ViT, proprio (the earlier shipped shape), no stage 0")]
def wilson(k,n,z=1.96):
    p=k/n; d=1+z*z/n; c=(p+z*z/(2*n))/d; h=z*math.sqrt(p*(1-p)/n+z*z/(4*n*n))/d
    return 100*(c-h),100*(c+h)
print("| variant | t = 0 error at 250 / 500 / 1000 updates (trainer, 8 episodes) | t = 0 error, probe (20 episodes) / mean / NN baselines | named-object rate | moves: image / instruction / proprio zeroed | grounding head on panda renders: pick_cube / all four tasks (error, right object) | closed-loop pick_cube, 20 / 50 episodes |")
print("|---|---|---|---:|---|---|---|")
for v,desc in rows:
    d=f"{R}/train/{v}/stage1"
    if not os.path.exists(f"{R}/results/{v}/probe.json"):
        print(f"| {desc} | (not run) | | | | | |"); continue
    h=list(csv.DictReader(open(f"{d}/heldout.csv")))
    t0={int(r["step"]):float(r["t0_err_cm"]) for r in h if r.get("t0_err_cm")}
    t0s=" / ".join(f"{t0[s]:.1f}" if s in t0 else "—" for s in (250,500,1000))+" cm"
    p=json.load(open(f"{R}/results/{v}/probe.json")); m=p["motion"]; g=p["grounding"]["panda"]["pick_cube"]; ga=p["grounding"]["panda"]["all"]
    rep=open(f"{R}/results/{v}/eval/report.md").read()
    mm=re.search(r"\| panda/pick_cube \| ([\d.]+) \| (\d+) \|",rep); pct=float(mm.group(1)); n=int(mm.group(2)); k=round(pct*n/100)
    lo,hi=wilson(k,n)
    e50=f"{R}/results/{v}/eval50/report.md"
    s50="—"
    if os.path.exists(e50):
        m5=re.search(r"\| panda/pick_cube \| ([\d.]+) \| (\d+) \|",open(e50).read()); p5=float(m5.group(1)); n5=int(m5.group(2)); k5=round(p5*n5/100); l5,h5=wilson(k5,n5)
        s50=f"**{k5} / {n5} ({p5:.0f} %, CI {l5:.0f}–{h5:.0f} %)**"
    print(f"| {desc} | {t0s} | {100*m['err_m']:.1f} / {100*m['err_mean_baseline_m']:.1f} / {100*m['err_nn_baseline_m']:.1f} cm | {100*m['named_rate']:.0f} % | {100*m['move_image_m']:.1f} / {100*m['move_text_m']:.1f} / {100*m['move_proprio_m']:.1f} cm | {100*g['err_m_mean']:.1f} cm, {100*g['right_object']:.0f} % / {100*ga['err_m_mean']:.1f} cm, {100*ga['right_object']:.0f} % | {k} / {n} ({pct:.0f} %, CI {lo:.0f}–{hi:.0f} %); {s50} |")
