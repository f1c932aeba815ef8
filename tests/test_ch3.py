"""Chapter 3 a contrario cGAN: the loss (known values), the derangement, the conditionality test on
cases with a known answer, the networks' shapes and receptive field, the GAN metrics."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from depthcast.config import preset
from depthcast.experiments.ch3.common import (Objective, PairedCGAN, PairedDataset, auc, cgan_step, decision_summary,
                                              fixed_acontrario, histogram, one_hot, optimal_discriminator,
                                              pairing_scores, separation)
from depthcast.losses.acontrario import (LAMBDA_STRATEGIES, PAIRINGS, acontrario_conditions, acontrario_labels,
                                         derangement, discriminator_loss, generator_adversarial_loss, lambdas,
                                         pairing_losses)
from depthcast.metrics.gan import (fit_bins, frechet_distance, kernel_distance, ndb, nyu_depth_errors, patches,
                                  split_inception_score)
from depthcast.models.biggan import BigGanGenerator, Classifier, ProjectionDiscriminator
from depthcast.models.pix2pix import (ConditionalPatchD, DOut, MultiscalePatchD, UnetGenerator, depth_resnet_generator,
                                      feature_matching_loss)
from depthcast.models.spade import FpseDiscriminator, SpadeGenerator

torch.set_num_threads(1)
LOG2 = math.log(2)


# --------------------------------------------------------------------------------- derangement

@pytest.mark.parametrize("n", [2, 3, 5, 17])
def test_derangement_is_a_permutation_without_fixed_point(n):
    g = torch.Generator().manual_seed(n)
    for _ in range(50):
        p = derangement(n, g)
        assert sorted(p.tolist()) == list(range(n))
        assert not (p == torch.arange(n)).any()


def test_derangement_is_uniform_over_derangements():
    # n = 3 has exactly two derangements, (1, 2, 0) and (2, 0, 1): each about half of the draws
    g = torch.Generator().manual_seed(0)
    draws = [tuple(derangement(3, g).tolist()) for _ in range(2000)]
    assert set(draws) == {(1, 2, 0), (2, 0, 1)}
    assert 0.45 < draws.count((1, 2, 0)) / len(draws) < 0.55


def test_batch_of_one_needs_another_samples_condition():
    x = torch.zeros(1, 2, 4, 4)
    other = torch.ones(1, 2, 4, 4)
    with pytest.raises(ValueError, match="derangement"):
        derangement(1)
    with pytest.raises(ValueError, match="other"):
        acontrario_conditions(x)
    assert torch.equal(acontrario_conditions(x, other), other)
    x2 = torch.arange(4.0).view(4, 1)
    xt = acontrario_conditions(x2, None, torch.Generator().manual_seed(1))
    assert not (xt == x2).any() and sorted(xt.flatten().tolist()) == [0, 1, 2, 3]


def test_acontrario_labels_are_always_another_class_and_cover_the_others():
    labels = torch.full((3000,), 4)
    wrong = acontrario_labels(labels, 10, torch.Generator().manual_seed(0))
    assert not (wrong == 4).any()
    assert set(wrong.tolist()) == set(range(10)) - {4}


def test_paired_dataset_other_condition_is_never_the_items_own():
    x = torch.arange(5.0).view(5, 1, 1, 1).expand(5, 1, 4, 4).clone()
    ds = PairedDataset(x, x.clone(), jitter=1.0)
    torch.manual_seed(0)
    for i in range(5):
        for _ in range(10):
            xi, yi, other = ds[i]
            assert torch.equal(xi, yi) and other[0, 0, 0] != xi[0, 0, 0]


# ----------------------------------------------------------------------------- the loss values

def _scores(value):
    return {k: torch.full((2, 1, 3, 3), value) for k in PAIRINGS}


def test_bce_losses_at_zero_logits_are_log2_per_pairing_and_weighted_by_strategy():
    s = _scores(0.0)
    for k, v in pairing_losses(s, "bce").items():
        assert v.item() == pytest.approx(LOG2), k
    expected = {"baseline": 2, "strategy1": 4, "strategy2": 1 + 3 / 3, "strategy3": 1.5}
    for strategy, factor in expected.items():
        loss, _ = discriminator_loss(s, lambdas(strategy), "bce")
        assert loss.item() == pytest.approx(factor * LOG2), strategy


def test_bce_terms_read_real_conditional_as_real_and_the_rest_as_fake():
    # a perfect D (real-conditional +10, the three others -10): every term ~0; swapped: ~10 each
    good = {k: torch.full((1, 1, 2, 2), 10.0 if k == "real_conditional" else -10.0) for k in PAIRINGS}
    bad = {k: -v for k, v in good.items()}
    assert discriminator_loss(good, lambdas("strategy1"), "bce")[0].item() < 1e-3
    per = pairing_losses(bad, "bce")
    for k in PAIRINGS:
        assert per[k].item() == pytest.approx(10.0, abs=1e-3)


def test_hinge_known_values():
    s = {"real_conditional": torch.tensor([2.0, 0.5]), "generated_conditional": torch.tensor([-2.0, 0.5]),
         "real_acontrario": torch.tensor([0.0]), "generated_acontrario": torch.tensor([-1.0])}
    per = pairing_losses(s, "hinge")
    assert per["real_conditional"].item() == pytest.approx((0 + 0.5) / 2)
    assert per["generated_conditional"].item() == pytest.approx((0 + 1.5) / 2)
    assert per["real_acontrario"].item() == pytest.approx(1.0)
    assert per["generated_acontrario"].item() == pytest.approx(0.0)
    assert discriminator_loss(s, lambdas("strategy1"), "hinge")[0].item() == pytest.approx(0.25 + 0.75 + 1.0)
    assert generator_adversarial_loss(torch.tensor([1.0, 3.0]), "hinge").item() == pytest.approx(-2.0)
    assert generator_adversarial_loss(torch.tensor([0.0]), "bce").item() == pytest.approx(LOG2)


def test_the_baseline_gets_no_gradient_from_the_acontrario_pairings():
    s = {k: torch.randn(2, 1, 3, 3, requires_grad=True) for k in PAIRINGS}
    loss, logged = discriminator_loss(s, lambdas("baseline"), "bce")
    loss.backward()
    assert s["real_acontrario"].grad is None and s["generated_acontrario"].grad is None
    assert s["real_conditional"].grad is not None
    assert set(logged) == set(PAIRINGS)   # still logged (fig:mIoU a)
    with pytest.raises(ValueError, match="no scores"):
        discriminator_loss({"real_conditional": s["real_conditional"]}, lambdas("strategy1"))


def test_multiscale_scores_are_averaged_over_maps():
    s = {"real_conditional": [torch.zeros(1, 1, 4, 4), torch.full((1, 1, 2, 2), 100.0)]}
    assert pairing_losses(s, "bce")["real_conditional"].item() == pytest.approx(LOG2 / 2, abs=1e-6)


def test_lambda_strategies_match_the_appendix():
    assert LAMBDA_STRATEGIES["strategy1"] == (1, 1, 1, 1)
    assert LAMBDA_STRATEGIES["strategy2"] == pytest.approx((1, 1 / 3, 1 / 3, 1 / 3))
    assert LAMBDA_STRATEGIES["strategy3"] == (0.5, 0.5, 0.5, 0)
    assert not LAMBDA_STRATEGIES["baseline"].uses_acontrario and LAMBDA_STRATEGIES["strategy3"].uses_acontrario
    with pytest.raises(ValueError, match="strategy"):
        lambdas("strategy9")


# ------------------------------------------------------- baseline and twin differ only in D's loss

class _Recorder:
    def __init__(self):
        self.losses = {}

    def __call__(self, name, loss):
        self.losses[name] = loss.detach().clone()
        return float(loss.detach())


def _tiny_pair(seed):
    torch.manual_seed(seed)
    return PairedCGAN(UnetGenerator(2, 3, 4, 3, dropout=0.0), ConditionalPatchD(2, 3, 4, 2))


def test_twins_share_the_generator_loss_and_differ_by_exactly_the_acontrario_terms():
    torch.manual_seed(0)
    x = one_hot(torch.randint(0, 2, (4, 16, 16)), 2)
    batch = (x, torch.rand(4, 3, 16, 16) * 2 - 1, x.clone())
    rec = {}
    for strategy in ("baseline", "strategy1"):
        m, r = _tiny_pair(0), _Recorder()
        torch.manual_seed(1)  # same derangement
        logs = cgan_step(m, batch, r, Objective(lambdas(strategy), "bce", l1=100.0))
        rec[strategy] = (r.losses, logs)
    (lb, logb), (la, loga) = rec["baseline"], rec["strategy1"]
    assert torch.equal(lb["generator"], la["generator"])
    for k in PAIRINGS:
        assert torch.allclose(logb[f"d_{k}"], loga[f"d_{k}"])
    extra = loga["d_real_acontrario"] + loga["d_generated_acontrario"]
    assert la["discriminator"].item() == pytest.approx((lb["discriminator"] + extra).item(), rel=1e-6)


# ------------------------------------------------------- the conditionality test, known answers

def _toy(n=48, size=16, seed=0):
    """x: two-class maps of random 4x4 blocks; y: class 0 red, class 1 blue — y is a function of x,
    and any other sample's x disagrees with y on about half of the blocks, everywhere."""
    g = torch.Generator().manual_seed(seed)
    blocks = torch.randint(0, 2, (n, size // 4, size // 4), generator=g)
    lab = blocks.repeat_interleave(4, 1).repeat_interleave(4, 2)
    x = one_hot(lab, 2)
    y = torch.stack([x[:, 0], torch.zeros_like(x[:, 0]), x[:, 1]], 1) * 2 - 1
    return x, y


class _GreyGenerator(nn.Module):
    """An unconditional generator: the same grey image whatever the input."""

    def __init__(self):
        super().__init__()
        self.dummy = nn.Parameter(torch.zeros(()))

    def forward(self, x):
        return torch.zeros(len(x), 3, *x.shape[-2:]) + 0 * self.dummy


class _IgnoresX(nn.Module):
    def __init__(self, d):
        super().__init__()
        self.d = d

    def forward(self, x, y):
        return self.d(torch.zeros_like(x), y)


def _optimal(D, strategy, steps=150):
    torch.manual_seed(0)
    x, y = _toy()
    ds = PairedDataset(x, y, jitter=1.0)
    D_opt, losses = optimal_discriminator(_GreyGenerator(), D, ds, Objective(lambdas(strategy)), steps, 2e-3, 8, seed=0)
    xv, yv = _toy(32, seed=1)
    sc = pairing_scores(_GreyGenerator(), D_opt, xv, yv, fixed_acontrario(xv))
    return decision_summary(sc), sc, losses


def test_a_discriminator_ignoring_x_accepts_acontrario_pairs():
    torch.manual_seed(0)
    summary, sc, _ = _optimal(_IgnoresX(ConditionalPatchD(2, 3, 8, 2)), "baseline")
    assert summary["real_conditional"]["patches_judged_real"] > 0.9
    assert summary["real_acontrario"]["patches_judged_real"] > 0.9       # it cannot tell: accepted
    assert summary["generated_conditional"]["patches_judged_real"] < 0.1
    # and it gives a real pair and its a contrario twin exactly the same score: no separation at all
    assert np.allclose(sc["real_conditional"], sc["real_acontrario"])
    sep = separation(sc)
    assert sep["auc_real"] == pytest.approx(0.5, abs=0.02) and sep["paired_preference"] < 0.2


def test_a_discriminator_trained_on_acontrario_pairs_rejects_them():
    torch.manual_seed(0)
    summary, sc, losses = _optimal(ConditionalPatchD(2, 3, 8, 2), "strategy1")
    assert separation(sc)["auc_real"] > 0.95 and separation(sc)["paired_preference"] > 0.95
    assert summary["real_conditional"]["images_judged_real"] > 0.9
    assert summary["real_acontrario"]["images_judged_real"] < 0.1
    assert 1 - summary["real_acontrario"]["patches_judged_real"] > 0.8
    assert summary["generated_acontrario"]["patches_judged_real"] < 0.1
    assert np.mean(losses[-10:]) < np.mean(losses[:10])


def test_auc_known_values():
    assert auc(np.array([2.0, 3.0]), np.array([0.0, 1.0])) == 1.0
    assert auc(np.array([0.0, 1.0]), np.array([2.0, 3.0])) == 0.0
    assert auc(np.ones(5), np.ones(7)) == 0.5
    assert auc(np.array([1.0, 3.0]), np.array([2.0])) == 0.5


def test_histogram_counts_every_patch_on_shared_edges():
    sc = {k: np.random.default_rng(i).normal(i, 1, (5, 9)) for i, k in enumerate(PAIRINGS)}
    h = histogram(sc, bins=10)
    assert len(h["edges"]) == 11
    for k in PAIRINGS:
        assert sum(h[k]) == 45


# ------------------------------------------------------------------------------------ networks

def test_unet_and_depth_generator_shapes_and_outputs():
    g = UnetGenerator(19, 3, 8, 5)
    assert g(torch.randn(2, 19, 32, 64)).shape == (2, 3, 32, 64)
    with pytest.raises(ValueError, match="multiple"):
        g(torch.randn(1, 19, 40, 64))
    d = depth_resnet_generator(3, 8, 2)
    out = d(torch.randn(2, 3, 32, 48))
    assert out.shape == (2, 1, 32, 48) and (out >= 0).all() and isinstance(d.net[-1], nn.ReLU)


def test_patchgan_n3_has_a_70_pixel_receptive_field():
    D = ConditionalPatchD(1, 2, 4, 3, norm="none")
    x = torch.zeros(1, 1, 128, 128)
    y = torch.randn(1, 2, 128, 128, requires_grad=True)
    s = D(x, y).scores[0]
    h, w = s.shape[-2:]
    s[0, 0, h // 2, w // 2].backward()
    rows = torch.nonzero(y.grad.abs().sum((0, 1)).sum(1)).flatten()
    cols = torch.nonzero(y.grad.abs().sum((0, 1)).sum(0)).flatten()
    assert int(rows.max() - rows.min() + 1) == 70 and int(cols.max() - cols.min() + 1) == 70


def test_multiscale_spade_fpse_and_feature_matching():
    x, y = one_hot(torch.randint(0, 4, (2, 32, 64)), 4), torch.randn(2, 3, 32, 64)
    ms = MultiscalePatchD(4, 3, 4, 2, num_d=2)
    out = ms(x, y)
    assert len(out.scores) == 2 and out.scores[1].shape[-1] < out.scores[0].shape[-1]
    assert feature_matching_loss(out, out).item() == 0.0
    assert feature_matching_loss(ms(x, y + 1), out).item() > 0
    sp = SpadeGenerator(4, 3, 4, 3)
    assert sp(x).shape == (2, 3, 32, 64)
    fp = FpseDiscriminator(4, 3, 4)
    o = fp(x, y)
    assert isinstance(o, DOut) and len(o.scores) == 3 and all(s.shape[1] == 1 for s in o.scores)
    # the semantic embedding makes the score depend on the label map
    assert not torch.allclose(fp(x.flip(0), y).scores[0], o.scores[0])


def test_biggan_generator_projection_discriminator_and_classifier():
    G = BigGanGenerator(10, z_dim=16, ch=4, embed_dim=8, n_blocks=3)
    labels = torch.tensor([0, 3])
    img = G(torch.randn(2, 16), labels)
    assert img.shape == (2, 3, 32, 32) and img.abs().max() <= 1
    D = ProjectionDiscriminator(10, 4, 3)
    s = D(labels, img).scores[0]
    assert s.shape == (2, 1)
    assert not torch.allclose(D(torch.tensor([5, 7]), img).scores[0], s)   # the projection reads the class
    c = Classifier(10, 4)
    assert c(torch.rand(2, 3, 32, 32)).shape == (2, 10) and c.features(torch.rand(2, 3, 32, 32)).shape == (2, 16)


# ------------------------------------------------------------------------------------- metrics

def test_fid_known_values():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(4000, 3))
    assert frechet_distance(a, a) == pytest.approx(0.0, abs=1e-6)
    shift = np.array([1.0, 2.0, 0.0])
    assert frechet_distance(a, a + shift) == pytest.approx(5.0, rel=1e-6)   # same covariance: |Δμ|²
    # independent Gaussians N(0, I) and N(0, 4 I) in 3-D: Tr(I + 4I − 2·2I) = 3
    b = rng.normal(size=(20000, 3)) * 2
    assert frechet_distance(rng.normal(size=(20000, 3)), b) == pytest.approx(3.0, abs=0.1)


def test_kernel_distance_known_values():
    # every sample in one subset: the unbiased MMD² with k(x, y) = (x·y / D + 1)³, by hand
    x, y = [0.0, 1.0, 2.0], [1.0, 2.0, 4.0]

    def k(u, v):
        return (u * v + 1) ** 3

    m = len(x)
    xx = sum(k(u, v) for i, u in enumerate(x) for j, v in enumerate(x) if i != j)
    yy = sum(k(u, v) for i, u in enumerate(y) for j, v in enumerate(y) if i != j)
    xy = sum(k(u, v) for u in x for v in y)
    expected = (xx + yy) / (m * (m - 1)) - 2 * xy / m**2
    mean, std = kernel_distance(np.array(x)[:, None], np.array(y)[:, None], subsets=5)
    assert mean == pytest.approx(expected) and std == pytest.approx(0.0, abs=1e-9)
    rng = np.random.default_rng(0)
    same = kernel_distance(rng.normal(size=(600, 8)), rng.normal(size=(600, 8)), subsets=20, subset_size=300)
    apart = kernel_distance(rng.normal(size=(600, 8)), rng.normal(1.0, 1.0, size=(600, 8)), subsets=20, subset_size=300)
    assert abs(same[0]) < 3 * same[1] + 1e-3 < apart[0]
    r, f = rng.normal(size=(50, 2)), rng.normal(size=(50, 2))
    assert kernel_distance(r, f, subset_size=20, seed=3) == kernel_distance(r, f, subset_size=20, seed=3)


def test_inception_score_known_values():
    confident = 30 * np.eye(10)[np.arange(1000) % 10]                 # logits: one sure class each
    assert split_inception_score(confident)[0] == pytest.approx(10.0, rel=0.05)
    sorted_by_class = 30 * np.eye(10)[np.repeat(np.arange(10), 100)]  # as generated, class by class
    assert split_inception_score(sorted_by_class)[0] == pytest.approx(10.0, rel=0.05)
    assert split_inception_score(np.tile(30 * np.eye(10)[:1], (1000, 1)))[0] == pytest.approx(1.0)
    assert split_inception_score(np.zeros((1000, 10)))[0] == pytest.approx(1.0)   # uniform: no information
    logits = np.random.default_rng(0).normal(0, 3, (500, 10))
    assert split_inception_score(logits, seed=1) == split_inception_score(logits, seed=1)   # fixed permutation


def test_ndb_known_answers():
    rng = np.random.default_rng(0)
    train = np.concatenate([rng.normal(-5, 0.1, (500, 2)), rng.normal(5, 0.1, (500, 2))])
    bins = fit_bins(train, 2, seed=0)
    assert sorted(bins.cluster_centers_[:, 0].round()) == [-5.0, 5.0]
    tb = bins.predict(train)
    assert ndb(tb, tb, 2) == (0, 0.0)
    collapsed = bins.predict(rng.normal(5, 0.1, (500, 2)))   # every sample in one mode
    assert ndb(tb, collapsed, 2) == (2, 1.0)
    p = patches(np.arange(2 * 4 * 6).reshape(2, 4, 6).astype(float), 2)
    assert p.shape == (12, 4) and p[0].tolist() == [0, 1, 6, 7]


def test_nyu_depth_errors_known_values():
    gt = np.array([1.0, 2.0, 4.0])
    zero = nyu_depth_errors(gt, gt)
    assert all(v == pytest.approx(0.0) for v in zero.values())
    double = nyu_depth_errors(gt, 2 * gt)
    assert double["rmse_log"] == pytest.approx(math.log(2))
    assert double["si_log"] == pytest.approx(0.0, abs=1e-6)   # a global scale is forgiven by si-log
    assert double["log10"] == pytest.approx(math.log10(2))
    assert double["abs_rel"] == pytest.approx(1.0)


def test_every_preset_has_a_ch3_section_that_fits_its_networks():
    for name in ("smoke", "cpu", "paper"):
        c = preset(name).ch3
        assert c.depth.seeds >= 2 and c.label2image.lengths[-1] == 1.0
        assert c.city_height % 2**c.label2image.num_downs == 0 and c.city_width % 2**c.label2image.num_downs == 0
        assert c.depth.height % 4 == 0 and c.depth.width % 4 == 0
    assert preset("cpu").ch3.depth.seeds == 6 and preset("paper").ch3.depth.n_blocks == 9
