"""Each member's training subset: whole scenes (default) or single samples."""

import numpy as np

from upen_pipeline.training.fit import member_subset


def test_scene_subsets_take_whole_scenes_and_differ_between_members():
    scene_of = np.repeat(np.arange(10), 7)  # 10 scenes of 7 samples
    subsets = [member_subset(scene_of, 0.5, seed=0, member_index=k) for k in range(4)]
    for subset in subsets:
        scenes = np.unique(scene_of[subset])
        assert len(scenes) == 5 and len(subset) == 35  # every sample of the 5 chosen scenes
    assert len({tuple(np.unique(scene_of[s])) for s in subsets}) > 1
    again = member_subset(scene_of, 0.5, seed=0, member_index=2)
    assert np.array_equal(again, subsets[2])


def test_sample_subsets_are_the_authors_percentage():
    scene_of = np.repeat(np.arange(10), 7)
    subset = member_subset(scene_of, 0.7, seed=1, member_index=0, by="sample")
    assert len(subset) == 49 and len(np.unique(subset)) == 49
    assert len(np.unique(scene_of[subset])) > 5  # samples of nearly every scene
