"""Metrics on hand-computed 2x2 / 3x3 examples, and the KITTI devkit curves against a transcription
of the devkit's own histogram code."""

from __future__ import annotations

import numpy as np
import pytest

from psvnet.metrics import confusion_counts, kitti_scores, metrics_from_counts, reduce_counts, threshold_counts

PRED_A = np.array([[1, 0], [1, 1]], bool)
LABEL_A = np.array([[1, 0], [0, 255]], np.uint8)  # tp, tn, fp, ignored


def test_confusion_counts_2x2_with_ignore():
    assert confusion_counts(PRED_A, LABEL_A).tolist() == [1, 1, 0, 1]
    m = metrics_from_counts(confusion_counts(PRED_A, LABEL_A))
    assert m["iou"] == pytest.approx(1 / 2)
    assert m["accuracy"] == pytest.approx(2 / 3)
    assert m["precision"] == pytest.approx(1 / 2)
    assert m["recall"] == pytest.approx(1.0)
    assert m["f"] == pytest.approx(2 / 3)


def test_shape_mismatch_names_both_shapes():
    with pytest.raises(ValueError, match=r"\(2, 3\).*\(2, 2\)"):
        confusion_counts(np.zeros((2, 3), bool), LABEL_A)
    with pytest.raises(ValueError, match=r"\(3, 2\).*\(2, 2\)"):
        threshold_counts(np.zeros((3, 2)), LABEL_A)


def test_reductions_per_image_and_pooled():
    pred_b = np.array([[1, 1, 0], [1, 1, 0], [0, 0, 0]], bool)
    label_b = np.array([[1, 1, 1], [1, 1, 1], [0, 0, 0]], np.uint8)  # tp 4, fp 0, fn 2, tn 3
    counts = np.stack([confusion_counts(PRED_A, LABEL_A), confusion_counts(pred_b, label_b)])
    assert counts[1].tolist() == [4, 0, 2, 3]
    per_image = reduce_counts(counts, "per_image")
    assert per_image["iou"]["mean"] == pytest.approx((1 / 2 + 4 / 6) / 2)
    assert per_image["iou"]["std"] == pytest.approx(abs(1 / 2 - 4 / 6) / 2)  # population std
    assert per_image["iou"]["n"] == 2
    pooled = reduce_counts(counts, "pooled")
    assert pooled["iou"] == pytest.approx(5 / 8)
    assert pooled["accuracy"] == pytest.approx(9 / 12)
    assert pooled["precision"] == pytest.approx(5 / 6)
    assert pooled["recall"] == pytest.approx(5 / 7)
    assert pooled["f"] == pytest.approx(10 / 13)
    with pytest.raises(ValueError, match="reduction"):
        reduce_counts(counts, "mean")


def test_undefined_metrics_are_left_out_of_the_mean():
    empty = confusion_counts(np.zeros((2, 2), bool), np.zeros((2, 2), np.uint8))  # no positives at all
    assert empty.tolist() == [0, 0, 0, 4]
    counts = np.stack([empty, confusion_counts(PRED_A, LABEL_A)])
    per_image = reduce_counts(counts, "per_image")
    assert per_image["iou"] == {"mean": pytest.approx(0.5), "std": 0.0, "n": 1}
    assert per_image["accuracy"]["n"] == 2
    assert reduce_counts(empty[None], "pooled")["iou"] is None


def test_threshold_counts_hand_example():
    prob = np.array([[0.0, 0.5], [1.0, 0.2]])  # quantised 0, 128, 255, 51
    label = np.array([[1, 0], [1, 255]], np.uint8)
    c = threshold_counts(prob, label)
    assert c.shape == (256, 4)
    assert c[0].tolist() == [2, 1, 0, 0]
    assert c[1].tolist() == [1, 1, 1, 0]
    assert c[128].tolist() == [1, 1, 1, 0]
    assert c[129].tolist() == [1, 0, 1, 1]
    assert c[255].tolist() == [1, 0, 1, 1]
    scores = kitti_scores(c)
    assert scores["maxF"] == pytest.approx(0.8)  # threshold 0: P 2/3, R 1
    assert scores["threshold"] == 0.0
    assert scores["recall"] == pytest.approx(1.0)
    # recall levels 0..0.5 reach precision 1 (thresholds >= 129), levels 0.6..1.0 only 2/3
    assert scores["AP"] == pytest.approx((6 * 1.0 + 5 * 2 / 3) / 11)


def _devkit_eval_exp(gt_bin, cur_prob, thres, valid_area):
    """The KITTI road devkit's evalExp (helper.py), transcribed."""
    thres_inf = np.concatenate(([-np.inf], thres, [np.inf]))
    fn_hist = np.histogram(cur_prob[gt_bin & valid_area], bins=thres_inf)[0]
    fn = np.cumsum(fn_hist)[0:len(thres)]
    fp_hist = np.histogram(cur_prob[~gt_bin & valid_area], bins=thres_inf)[0]
    fp = np.flipud(np.cumsum(np.flipud(fp_hist)))[1:1 + len(thres)]
    return fn, fp, np.sum(gt_bin & valid_area), np.sum(~gt_bin & valid_area)


def _devkit_maxf_ap(pos, neg, fn, fp):
    tp = pos - fn
    recall = tp / float(pos)
    precision = tp / (tp + fp + 1e-10)
    bad = (recall == 0) & (precision == 0)
    recall, precision = recall[~bad], precision[~bad]
    ap = np.mean([max(precision[np.where(recall >= i)]) for i in np.arange(0, 1.1, 0.1)])
    f = 2 * precision * recall / (precision + recall + 1e-10)
    return f.max(), ap


def test_kitti_curves_match_the_devkit_on_random_maps():
    rng = np.random.default_rng(0)
    label = rng.choice(np.array([0, 1, 255], np.uint8), size=(40, 60), p=[0.5, 0.4, 0.1])
    prob = np.clip(0.35 * (label == 1) + rng.random((40, 60)) * 0.7, 0, 1)
    q = np.rint(prob * 255).astype(np.uint8)
    fn, fp, pos, neg = _devkit_eval_exp(label == 1, q.astype("f4") / 255.0, np.arange(256) / 255.0, label != 255)
    ours = threshold_counts(prob, label)
    assert ours[:, 2].tolist() == fn.tolist()
    assert ours[:, 1].tolist() == fp.tolist()
    assert (ours[:, 0] + ours[:, 2] == pos).all() and (ours[:, 1] + ours[:, 3] == neg).all()
    max_f, ap = _devkit_maxf_ap(pos, neg, fn, fp)
    scores = kitti_scores(ours)
    assert scores["maxF"] == pytest.approx(max_f, abs=1e-9)
    assert scores["AP"] == pytest.approx(ap, abs=1e-9)
    assert 0.5 < scores["maxF"] < 1.0


def test_kitti_scores_without_positives():
    c = threshold_counts(np.zeros((2, 2)), np.zeros((2, 2), np.uint8))
    assert kitti_scores(c)["maxF"] is None
    with pytest.raises(ValueError, match="256"):
        kitti_scores(np.zeros((10, 4)))


def test_real_kitti_gt_in_perspective_and_bev(real_data):
    from psvdata.geometry.bev import bev_pixel_map, to_bev
    from psvdata.io import read_png
    from psvdata.labels import IGNORE, decode_kitti_road_gt

    root = real_data / "kitti_road" / "training"
    label = decode_kitti_road_gt(read_png(root / "gt_image_2" / "um_road_000000.png"))
    calib = {}
    for line in (root / "calib" / "um_000000.txt").read_text().splitlines():
        key, values = line.split(":", 1)
        calib[key] = np.array(values.split(), float)
    pixel_map = bev_pixel_map(calib["P2"].reshape(3, 4), calib["R0_rect"].reshape(3, 3),
                              calib["Tr_cam_to_road"].reshape(3, 4), *label.shape)
    exact = (label == 1).astype(np.float32)
    shifted = np.roll(exact, 12, axis=0)  # the road predicted 12 rows too low
    for prob, perfect in ((exact, True), (shifted, False)):
        persp = threshold_counts(prob, label)
        bev = threshold_counts(to_bev(prob, pixel_map), to_bev(label, pixel_map, fill=IGNORE))
        # a hard map: every threshold in 1..255 gives the counts of the 0.5-thresholded prediction
        assert persp[128].tolist() == confusion_counts(prob >= 0.5, label).tolist() == persp[1].tolist()
        for counts in (persp, bev):
            max_f = kitti_scores(counts)["maxF"]
            assert max_f == pytest.approx(1.0) if perfect else 0.7 < max_f < 0.99
