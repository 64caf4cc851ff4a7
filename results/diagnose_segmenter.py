"""Diagnostic behind the perception note: which object's predicted masks cost CPM on safe_place.

The first 20 held-out safe_place scenes (instance split), the shipped primitives and
segmenter, K = 5: predicted masks on neither object, F only, A only, both; and the median
distance (cm) between each part's predicted and true centroid. Run from the repository root:
    python results/diagnose_segmenter.py > results/diagnose_segmenter.txt
"""
import numpy as np, torch
torch.set_num_threads(1)
from cpmlang.bench.sampler import test_scenes
from cpmlang.compose.pipeline import load_primitives, run_skill
from cpmlang.lang import load_skill
from cpmlang.paths import skills_dir
from cpmlang.perception.segmenter import load_segmenter, predict_masks
from cpmlang.errors import CpmError
from cpmlang.sim import make_scene, score_trajectory
seg = load_segmenter()
graph = load_skill(skills_dir() / 'safe_place.cpm')
prims = load_primitives([c.relation for c in graph.constraints])
demos = test_scenes('data', 'safe_place', 20, 'instance')
for which in ['none', 'function', 'anchor', 'both']:
    scores = []; shifts = {}
    for d in demos:
        scene = make_scene(d.function_category, d.anchor_category, d.scene_seed)
        for name in (['function', 'anchor'] if which == 'both' else [which] if which != 'none' else []):
            obs = getattr(scene, name)
            true = {p: obs.part_points(p).mean(0) for p in obs.part_names}
            obs.part_names, obs.part_masks = predict_masks(seg, obs.points)
            for p in obs.part_names:
                if p in true: shifts.setdefault(f'{name}:{p}', []).append(np.linalg.norm(obs.part_points(p).mean(0) - true[p]) * 100)
        try:
            r = run_skill(graph, scene, 5, seed=0, primitives=prims)
            scores += [score_trajectory(scene, 'safe_place', p).score for p in r.poses]
        except CpmError:  # a required part not found: the run fails
            scores += [0.0] * 5
    print(which, round(np.mean(scores), 1), {k: round(float(np.median(v)), 2) for k, v in shifts.items()})
