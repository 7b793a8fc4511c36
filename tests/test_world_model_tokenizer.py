"""Scene tokenizer: shapes, gradients, losses, codebook statistics, training, checkpoints, CLI."""

from __future__ import annotations

import itertools
import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from adr1.cli import main
from adr1.data.frames import FrameWindow
from adr1.occupancy.classes import FREE, NUM_CLASSES
from adr1.occupancy.ego import ego_footprints
from adr1.occupancy.frames import ORIGIN
from adr1.occupancy.grid import GridSpec
from adr1.train.checkpoint import CONFIG_FILE, CheckpointError
from adr1.train.metrics import METRICS_FILE
from adr1.train.run import RunMismatchError
from adr1.world_model.losses import LOVASZ_BINS, codebook_usage, focal_loss, lovasz_softmax, tokenizer_loss
from adr1.world_model.presets import TOKENIZER_TRAINING, TokenizerConfig, tokenizer_preset
from adr1.world_model.tokenizer import SceneTokenizer, class_ids
from adr1.world_model.tokenizer_quality import class_frequencies, reconstruction_quality
from adr1.world_model.train_tokenizer import (
    CURVE_FILE,
    QUALITY_FILE,
    FrameSampler,
    load_tokenizer,
    save_tokenizer,
    train_tokenizer,
)

SMALL_GRID = GridSpec(shape=(16, 16, 4), voxel=(1.0, 1.0, 1.0), range_min=(-8.0, -8.0, -1.0), name="small")


def small_config(grid: GridSpec = SMALL_GRID, **overrides) -> TokenizerConfig:
    base = TokenizerConfig(name="small", grid=grid, class_embed_dim=4, widths=(16, 16), latent_dim=16, codebook_size=32)
    return replace(base, **overrides)


def frame(grid: GridSpec = SMALL_GRID, batch: int = 2, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A structured frame: ground at z=0, free above, a few boxes of other classes, an ego box."""
    g = torch.Generator().manual_seed(seed)
    x, y, z = grid.shape
    sem = torch.full((batch, x, y, z), FREE, dtype=torch.long)
    sem[..., 0] = 11
    for b in range(batch):
        for _ in range(4):
            cls = int(torch.randint(1, 17, (1,), generator=g))
            i, j = (int(v) for v in torch.randint(0, x - 4, (2,), generator=g))
            sem[b, i : i + 4, j : j + 4, 1:3] = cls
    ego = torch.zeros_like(sem, dtype=torch.bool)
    ego[:, x // 2 - 2 : x // 2 + 2, y // 2 - 1 : y // 2 + 1, 1:2] = True
    valid = torch.ones_like(ego)
    return sem, ego, valid


def test_shapes_and_every_parameter_gets_a_gradient():
    config = small_config()
    model = SceneTokenizer(config)
    sem, ego, valid = frame()
    latents, indices, vq_loss = model.encode(sem, ego)
    assert latents.shape == (2, 16, 4, 4) and indices.shape == (2, 4, 4) and vq_loss.shape == ()
    class_logits, ego_logits = model.decode(latents)
    assert class_logits.shape == (2, NUM_CLASSES, 16, 16, 4) and ego_logits.shape == (2, 16, 16, 4)
    # a second step, after k-means initialisation, so the commitment loss is non-zero too
    class_logits, ego_logits, indices, vq_loss = model(sem, ego)
    parts = tokenizer_loss(class_logits, ego_logits, vq_loss, sem, ego, valid, config)
    assert set(parts) == {"total", "class", "lovasz", "ego", "vq"} and float(parts["vq"].detach()) > 0
    parts["total"].backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not bool(p.grad.abs().sum() > 0)]
    assert missing == []
    model.eval()
    latents, indices, _ = model.encode(sem, ego)
    assert torch.equal(model.lookup(indices), latents)


def test_wrong_frame_shape_is_refused():
    model = SceneTokenizer(small_config())
    sem, ego, _ = frame(GridSpec(shape=(8, 8, 4), voxel=(1, 1, 1), range_min=(0, 0, 0)))
    with pytest.raises(ValueError, match=r"semantics must be \[B, X, Y, Z\] = \[B, 16, 16, 4\]"):
        model.encode(sem, ego)


def test_presets_round_trip_and_build():
    for name in ("tiny", "paper"):
        config = tokenizer_preset(name)
        assert TokenizerConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    assert tokenizer_preset("tiny").latent_shape == (25, 25)
    assert tokenizer_preset("paper").latent_shape == (50, 50)
    with pytest.raises(ValueError, match="divisible"):
        small_config(grid=GridSpec(shape=(18, 16, 4), voxel=(1, 1, 1), range_min=(0, 0, 0)))
    with pytest.raises(ValueError, match=r"unknown key .depth."):
        TokenizerConfig.from_dict({**small_config().to_dict(), "depth": 3})


def _jaccard_loss(gt: set[int], predicted: set[int]) -> float:
    union = gt | predicted
    return 1.0 - len(gt & predicted) / len(union) if union else 0.0


def _lovasz_brute_force(probs: torch.Tensor, labels: torch.Tensor) -> float:
    """Lovász extension as the Choquet integral ∫_0^1 Δ({i : m_i >= t}) dt, with Δ the class's
    Jaccard loss when the voxels of the level set are mispredicted; mean over present classes."""
    losses = []
    n = labels.numel()
    for c in sorted(set(labels.tolist())):
        gt = {i for i in range(n) if labels[i] == c}
        errors = [abs(float(i in gt) - float(probs[i, c])) for i in range(n)]
        levels = sorted(set(errors) | {0.0})
        total = 0.0
        for low, high in itertools.pairwise(levels):
            wrong = {i for i in range(n) if errors[i] >= high}
            predicted = (gt - wrong) | (wrong - gt)
            total += (high - low) * _jaccard_loss(gt, predicted)
        losses.append(total)
    return sum(losses) / len(losses)


def test_lovasz_softmax_matches_brute_force():
    g = torch.Generator().manual_seed(3)
    logits = torch.randn(1, 3, 7, 1, 1, generator=g)
    labels = torch.tensor([0, 0, 1, 2, 2, 2, 0]).reshape(1, 7, 1, 1)
    probs = logits.softmax(1).reshape(3, 7).T
    expected = _lovasz_brute_force(probs, labels.reshape(-1))
    assert float(lovasz_softmax(logits, labels)) == pytest.approx(expected, rel=1e-5)


def test_lovasz_on_hard_predictions_is_the_jaccard_loss():
    # one-hot-like probabilities: class 0 gt {0, 1}, predicted {0, 2}: Jaccard loss 1 - 1/3;
    # class 1 gt {2}, predicted {1}: loss 1. Mean over present classes = (2/3 + 1) / 2.
    labels = torch.tensor([0, 0, 1]).reshape(1, 3, 1, 1)
    predicted = torch.tensor([0, 1, 0])
    logits = (torch.nn.functional.one_hot(predicted, 2).T.float() * 60.0).reshape(1, 2, 3, 1, 1)
    assert float(lovasz_softmax(logits, labels)) == pytest.approx((2 / 3 + 1) / 2, abs=1e-6)


def test_valid_mask_excludes_voxels():
    config = small_config()
    g = torch.Generator().manual_seed(1)
    logits = torch.randn(2, NUM_CLASSES, 16, 16, 4, generator=g)
    ego_logits = torch.randn(2, 16, 16, 4, generator=g)
    sem, ego, valid = frame()
    valid[:, :8] = False
    vq = torch.tensor(0.5)
    before = tokenizer_loss(logits, ego_logits, vq, sem, ego, valid, config)
    sem2, ego2, logits2, ego_logits2 = sem.clone(), ego.clone(), logits.clone(), ego_logits.clone()
    sem2[:, :8] = 3
    ego2[:, :8] = True
    logits2[:, :, :8] = 10.0 * torch.randn(2, NUM_CLASSES, 8, 16, 4, generator=g)
    ego_logits2[:, :8] = -7.0
    after = tokenizer_loss(logits2, ego_logits2, vq, sem2, ego2, valid, config)
    for key in before:
        assert float(after[key]) == pytest.approx(float(before[key]), rel=1e-6), key
    everything = tokenizer_loss(logits2, ego_logits2, vq, sem2, ego2, torch.ones_like(valid), config)
    assert float(everything["class"]) != pytest.approx(float(before["class"]))


def test_focal_gamma_zero_is_cross_entropy_and_weights_apply():
    g = torch.Generator().manual_seed(2)
    logits = torch.randn(1, 4, 5, 1, 1, generator=g)
    labels = torch.tensor([0, 1, 1, 3, 2]).reshape(1, 5, 1, 1)
    rows, target = logits.reshape(4, 5).T, labels.reshape(-1)
    weights = torch.tensor([1.0, 2.0, 0.5, 3.0])
    assert float(focal_loss(logits, labels, gamma=0.0)) == pytest.approx(float(torch.nn.functional.cross_entropy(rows, target)))
    assert float(focal_loss(logits, labels, gamma=0.0, class_weights=weights)) == pytest.approx(
        float(torch.nn.functional.cross_entropy(rows, target, weight=weights))
    )
    assert float(focal_loss(logits, labels, gamma=2.0)) < float(focal_loss(logits, labels, gamma=0.0))


def test_codebook_usage_hand_case():
    used, perplexity = codebook_usage(torch.tensor([[0, 0], [1, 1]]), codebook_size=4)
    assert used == 0.5 and perplexity == pytest.approx(2.0)
    used, perplexity = codebook_usage(torch.tensor([3, 3, 3]), codebook_size=8)
    assert used == 0.125 and perplexity == pytest.approx(1.0)
    with pytest.raises(ValueError, match="outside a codebook of 4"):
        codebook_usage(torch.tensor([4]), 4)


def test_tiny_model_overfits_one_frame():
    torch.manual_seed(0)
    config = small_config(widths=(32, 32), latent_dim=32, codebook_size=16)
    model = SceneTokenizer(config)
    sem, ego, valid = frame(batch=1, seed=5)
    optimizer = torch.optim.AdamW(model.parameters(), lr=3e-3)
    for _ in range(150):
        class_logits, ego_logits, _, vq_loss = model(sem, ego)
        loss = tokenizer_loss(class_logits, ego_logits, vq_loss, sem, ego, valid, config)["total"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    model.eval()
    with torch.no_grad():
        class_logits, ego_logits, _, _ = model(sem, ego)
    assert float((class_logits.argmax(1) == sem).float().mean()) > 0.95
    assert torch.equal(ego_logits > 0, ego)


def _tiny_grid_config(tiny_dataset) -> TokenizerConfig:
    return small_config(grid=tiny_dataset.grid, widths=(8, 8), latent_dim=8, codebook_size=16)


def test_resume_gives_the_same_next_loss(tiny_dataset, tmp_path):
    config = _tiny_grid_config(tiny_dataset)
    straight = train_tokenizer(
        tiny_dataset, tmp_path / "a", config, settings=replace(TOKENIZER_TRAINING, steps=3, batch_size=2, seed=4), progress=False
    )
    train_tokenizer(
        tiny_dataset, tmp_path / "b", config, settings=replace(TOKENIZER_TRAINING, steps=2, batch_size=2, seed=4), progress=False
    )
    resumed = train_tokenizer(
        tiny_dataset, tmp_path / "b", config, settings=replace(TOKENIZER_TRAINING, steps=3, batch_size=2, seed=4), progress=False
    )
    assert resumed["last"] == straight["last"]
    lines = [json.loads(line) for line in (tmp_path / "b" / METRICS_FILE).read_text().splitlines()]
    assert [r["step"] for r in lines] == [1, 2, 3]
    assert (tmp_path / "b" / CURVE_FILE).stat().st_size > 0


def test_checkpoint_of_another_grid_or_preset_is_refused(tiny_dataset, tmp_path):
    model = SceneTokenizer(small_config())
    save_tokenizer(tmp_path, model, step=0)
    with pytest.raises(CheckpointError, match=rf"{CONFIG_FILE}: field 'config.grid' is \(16, 16, 4\)"):
        load_tokenizer(tmp_path, expected=tokenizer_preset("tiny"))
    out = tmp_path / "run"
    train_tokenizer(
        tiny_dataset, out, _tiny_grid_config(tiny_dataset), settings=replace(TOKENIZER_TRAINING, steps=1, batch_size=1), progress=False
    )
    with pytest.raises(RunMismatchError, match=r"field config.name is 'small' there, 'tiny' now"):
        train_tokenizer(tiny_dataset, out, "tiny", settings=replace(TOKENIZER_TRAINING, steps=2, batch_size=1), progress=False)
    with pytest.raises(RunMismatchError, match=r"other settings: field training.seed is 0 there, 1 now; use another"):
        train_tokenizer(
            tiny_dataset,
            out,
            _tiny_grid_config(tiny_dataset),
            settings=replace(TOKENIZER_TRAINING, steps=2, batch_size=1, seed=1),
            progress=False,
        )


def test_cli_trains_and_says_where(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "tok"
    assert (
        main(["train-tokenizer", "--data", str(tiny_dataset.root), "--out", str(out), "--steps", "1", "--batch-size", "1", "--quiet"]) == 0
    )
    printed = capsys.readouterr().out
    assert f"wrote {out}" in printed and "step 1: loss" in printed
    info = json.loads((out / CONFIG_FILE).read_text())
    assert info["step"] == 1 and info["config"]["name"] == "tiny"


def test_output_bias_starts_the_decoder_at_the_prior():
    config = small_config()
    model = SceneTokenizer(config)
    z = config.grid.shape[2]
    share = torch.full((NUM_CLASSES, z), 0.01)
    share[FREE] = 1.0 - 0.01 * (NUM_CLASSES - 1)
    ego_share = torch.tensor([0.0, 0.02, 0.0, 0.0])
    model.init_output_bias(share, ego_share)
    with torch.no_grad():
        model.decoder[-1].weight.zero_()
        class_logits, ego_logits = model.decode(torch.randn(1, config.latent_dim, *config.latent_shape))
    assert torch.allclose(class_logits.softmax(1)[0, :, 3, 5], share, atol=1e-6)
    assert torch.allclose(torch.sigmoid(ego_logits[0, 3, 5]), ego_share.clamp(1e-6), atol=1e-6)
    with pytest.raises(ValueError, match=r"class_frequency \[18, 4\]"):
        model.init_output_bias(share[:, :2], ego_share)


def test_class_frequencies_count_valid_voxels_per_height():
    sem = torch.full((1, 2, 2, 2), FREE, dtype=torch.uint8)
    sem[0, :, :, 0] = 11
    sem[0, 0, 0, 0] = 4
    ego = torch.zeros(1, 2, 2, 2, dtype=torch.bool)
    ego[0, 1, 1, 1] = True
    valid = torch.ones_like(ego)
    valid[0, 1, 0, 0] = False
    share, ego_share = class_frequencies([{"semantics": sem, "ego": ego, "valid": valid}], NUM_CLASSES, 2)
    assert share[4, 0] == pytest.approx(1 / 3) and share[11, 0] == pytest.approx(2 / 3) and share[FREE, 1] == 1.0
    assert torch.allclose(share.sum(0), torch.ones(2)) and ego_share.tolist() == [0.0, 0.25]


class _Oracle(torch.nn.Module):
    """A tokenizer stand-in that decodes every frame exactly, the ego moved ``shift`` cells along x."""

    def __init__(self, config: TokenizerConfig, shift: int = 0) -> None:
        super().__init__()
        self.config, self.shift = config, shift

    def forward(self, semantics, ego):
        class_logits = torch.nn.functional.one_hot(semantics, NUM_CLASSES).movedim(-1, 1).float() * 60.0 - 30.0
        ego_logits = torch.where(torch.roll(ego, self.shift, dims=1), 30.0, -30.0)
        return class_logits, ego_logits, None, None


def test_reconstruction_quality_of_an_exact_and_a_shifted_decoder():
    sem, ego, valid = frame()
    batch = {"semantics": sem, "ego": ego, "valid": valid}
    exact = reconstruction_quality(_Oracle(small_config()), [batch])
    assert exact["miou"] == 100.0 and exact["obstacle_iou"] == 100.0 and exact["ego_iou"] == 100.0
    assert exact["ego_centroid_m"] == pytest.approx(0.0, abs=1e-5) and exact["frames"] == 2
    shifted = reconstruction_quality(_Oracle(small_config(), shift=2), [batch])
    # the 4-cell-long ego box moved by 2 cells of 1 m: IoU 2/6, centroid 2 m away
    assert shifted["ego_iou"] == pytest.approx(100 * 2 / 6) and shifted["ego_centroid_m"] == pytest.approx(2.0, abs=1e-4)


def test_training_measures_reconstruction_at_each_checkpoint(tiny_dataset, tmp_path):
    out = tmp_path / "tok"
    summary = train_tokenizer(
        tiny_dataset,
        out,
        _tiny_grid_config(tiny_dataset),
        replace(TOKENIZER_TRAINING, steps=2, batch_size=2, checkpoint_every=1),
        progress=False,
        validation_frames=3,
        validation_split="train",
    )
    quality = json.loads((out / QUALITY_FILE).read_text())
    assert quality["step"] == 2 and quality["frames"] == 3 and summary["quality"] == quality
    records = [json.loads(line) for line in (out / METRICS_FILE).read_text().splitlines()]
    assert all(0.0 <= r["val_miou"] <= 100.0 for r in records) and records[-1]["val_miou"] == quality["miou"]


def test_a_tokenizer_folder_of_the_old_format_is_refused_with_the_way_out(tiny_dataset, tmp_path):
    (tmp_path / "tokenizer.json").write_text(json.dumps({"version": 1, "step": 3}))
    (tmp_path / "tokenizer.safetensors").write_bytes(b"")
    with pytest.raises(
        CheckpointError,
        match=r"tokenizer of an older adr1 \(tokenizer.json \+ tokenizer.safetensors\).*"
        r"retrain it: adr1 train-tokenizer",
    ):
        load_tokenizer(tmp_path)
    with pytest.raises(CheckpointError, match="tokenizer of an older adr1"):
        train_tokenizer(
            tiny_dataset,
            tmp_path,
            _tiny_grid_config(tiny_dataset),
            settings=replace(TOKENIZER_TRAINING, steps=1, batch_size=1),
            progress=False,
        )


def _decoder_like(batch: int, grid: GridSpec = SMALL_GRID, seed: int = 0, scale: float = 3.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Leaf logits float[B, (C+1)*Z, X, Y] and their class part as the decoder's permuted view [B, C, X, Y, Z]."""
    x, y, z = grid.shape
    out = (scale * torch.randn(batch, (NUM_CLASSES + 1) * z, x, y, generator=torch.Generator().manual_seed(seed))).requires_grad_()
    return out, out.reshape(batch, NUM_CLASSES + 1, z, x, y).permute(0, 1, 3, 4, 2)[:, :NUM_CLASSES]


def _rows_reference(view: torch.Tensor, sem: torch.Tensor, valid: torch.Tensor, gamma: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Focal and sorted Lovász of the valid voxels only, copied into rows [N, C] (the layout before the memory-order change)."""
    rows = view.movedim(1, -1)[valid]
    target = sem[valid]
    log_p = torch.log_softmax(rows, dim=-1).gather(1, target[:, None]).squeeze(1)
    focal = (-((1.0 - log_p.exp()) ** gamma) * log_p).mean()
    lovasz = lovasz_softmax(rows.T.reshape(1, NUM_CLASSES, -1, 1, 1), target.reshape(1, -1, 1, 1), mode="sort")
    return focal, lovasz


def test_shared_log_softmax_in_memory_order_gives_the_values_and_gradients_of_selected_rows():
    config = small_config()
    sem, ego, valid = frame()
    valid[:, :5] = False
    out, view = _decoder_like(2)
    parts = tokenizer_loss(view, torch.zeros(2, 16, 16, 4), torch.tensor(0.0), sem, ego, valid, config, lovasz="sort")
    grad = torch.autograd.grad(parts["class"] + parts["lovasz"], out)[0]
    ref_out, ref_view = _decoder_like(2)
    focal, lovasz = _rows_reference(ref_view, sem, valid, config.focal_gamma)
    ref_grad = torch.autograd.grad(focal + lovasz, ref_out)[0]
    assert float(parts["class"].detach()) == pytest.approx(float(focal.detach()), rel=1e-6)
    assert float(parts["lovasz"].detach()) == pytest.approx(float(lovasz.detach()), rel=1e-6)
    assert torch.allclose(grad, ref_grad, rtol=1e-4, atol=1e-9)
    assert float(focal_loss(view, sem, valid).detach()) == pytest.approx(float(focal.detach()), rel=1e-6)


def _errors_in_bins(bins_of: list[int], bins: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Two-class logits whose class-0 probability puts voxel i's class-0 error in bin ``bins_of[i]`` (labels alternate)."""
    labels = torch.tensor([i % 2 for i in range(len(bins_of))])
    error = (torch.tensor(bins_of, dtype=torch.float64) + 0.5) / bins
    p0 = torch.where(labels == 0, 1.0 - error, error)
    logits = torch.stack([p0.log(), (1.0 - p0).log()]).float()
    return logits.reshape(1, 2, -1, 1, 1), labels.reshape(1, -1, 1, 1)


def test_histogram_lovasz_is_exact_with_one_voxel_per_bin_and_within_2_over_k_otherwise():
    # Two classes: a voxel's class-1 error equals its class-0 error, so one voxel per bin orders both exactly.
    logits, labels = _errors_in_bins([7, 2, 5, 0, 3, 6], bins=8)
    assert float(lovasz_softmax(logits, labels, bins=8)) == pytest.approx(float(lovasz_softmax(logits, labels, mode="sort")), abs=1e-6)
    g = torch.Generator().manual_seed(4)
    for bins in (1, 2, 4, 16, LOVASZ_BINS):
        for seed in range(5):
            logits = 2.0 * torch.randn(1, 5, 40, 1, 1, generator=g)
            labels = torch.randint(0, 5, (1, 40, 1, 1), generator=g)
            valid = torch.rand(1, 40, 1, 1, generator=g) > 0.2
            exact = float(lovasz_softmax(logits, labels, valid, mode="sort"))
            assert abs(float(lovasz_softmax(logits, labels, valid, bins=bins)) - exact) <= 2.0 / bins, (bins, seed)


def test_histogram_lovasz_with_fine_bins_follows_the_sort_in_value_and_gradient():
    sem, _, valid = frame(batch=2, seed=3)
    valid[:, -3:] = False
    out, view = _decoder_like(2, seed=2, scale=1.0)
    exact = lovasz_softmax(view, sem, valid, mode="sort")
    grad_exact = torch.autograd.grad(exact, out)[0]
    approx = lovasz_softmax(view, sem, valid)
    grad_approx = torch.autograd.grad(approx, out)[0]
    assert abs(float(approx.detach()) - float(exact.detach())) <= 2.0 / LOVASZ_BINS
    assert float((grad_approx - grad_exact).norm() / grad_exact.norm()) < 0.05
    with pytest.raises(ValueError, match="mode must be one of"):
        lovasz_softmax(view, sem, valid, mode="bucket")


def test_class_ids_is_argmax_on_the_decoders_view_ties_to_the_lowest_class():
    _, view = _decoder_like(2)
    assert torch.equal(class_ids(view.detach()), view.detach().argmax(1))
    tied = torch.zeros(1, NUM_CLASSES, 16, 4, 16).permute(0, 1, 2, 4, 3)
    tied[:, 3] = tied[:, 9] = 1.0
    assert torch.equal(class_ids(tied), torch.full((1, 16, 16, 4), 3))


def test_decoder_head_as_products_equals_its_convolution():
    model = SceneTokenizer(small_config())
    latents = torch.randn(2, 16, 4, 4)
    class_logits, ego_logits = model.decode(latents)
    out = model.decoder(latents).reshape(2, NUM_CLASSES + 1, 4, 16, 16).permute(0, 1, 3, 4, 2)
    assert torch.allclose(class_logits, out[:, :NUM_CLASSES], atol=1e-5) and torch.allclose(ego_logits, out[:, NUM_CLASSES], atol=1e-5)


def test_frame_sampler_reads_each_clip_once_and_gives_its_frames(tiny_dataset, monkeypatch):
    sampler = FrameSampler(tiny_dataset, "train", seed=2, frame="anchor")
    reads: list[str] = []
    load = tiny_dataset.load_clip
    monkeypatch.setattr(tiny_dataset, "load_clip", lambda item: reads.append(item) or load(item))
    for step in range(-(-2 * len(sampler) // 4)):  # two epochs
        batch = sampler.batch(step, 4)
    assert sorted(reads) == sorted(set(reads)) and len(reads) <= len(sampler.clips)
    item = int(sampler.order.indices(step, 4)[1])
    clip = load(sampler.clips[item // sampler.frames][1])
    frame_index = item % sampler.frames
    assert torch.equal(batch["semantics"][1], torch.from_numpy(clip.semantics[frame_index]))
    assert torch.equal(batch["ego"][1], torch.from_numpy(clip.ego[frame_index]).bool())
    assert torch.equal(batch["valid"][1], torch.from_numpy(clip.valid[frame_index]).bool())
    assert batch["ego"].dtype == torch.bool and batch["semantics"].dtype == torch.uint8


def test_frame_sampler_sees_extra_stores_ego_centred(tiny_dataset):
    ids = [e["id"] for e in tiny_dataset.entries(split="train")]
    sampler = FrameSampler(tiny_dataset, "train", seed=2, extra=[tiny_dataset])
    assert sampler.frame == "ego" and len(sampler) == (len(ids) + len(tiny_dataset.entries())) * sampler.frames
    assert [clip_id for _, clip_id in sampler.clips] == ids + [e["id"] for e in tiny_dataset.entries()]
    batch = sampler.batch(0, 6)
    ix, iy = ego_footprints(tiny_dataset.grid, ORIGIN).columns(0)
    footprint = torch.zeros(tiny_dataset.grid.bev_shape, dtype=torch.bool)
    footprint[ix, iy] = True
    assert all(torch.equal(ego.any(dim=-1), footprint) for ego in batch["ego"])  # every frame's ego stands at the origin
    item = int(sampler.order.indices(0, 6)[0])
    clip = tiny_dataset.load_clip(sampler.clips[item // sampler.frames][1])
    window = FrameWindow.of_clip(clip, 0, clip.num_frames).in_frame("ego")
    assert torch.equal(batch["semantics"][0], torch.from_numpy(window.semantics[item % sampler.frames]))
    assert torch.equal(batch["valid"][0], torch.from_numpy(window.valid[item % sampler.frames]))


def test_the_tokenizer_records_its_frame_and_data_and_resumes_only_with_them(tiny_dataset, tmp_path):
    config, out = _tiny_grid_config(tiny_dataset), tmp_path / "tok"
    settings = replace(TOKENIZER_TRAINING, steps=1, batch_size=1)
    train_tokenizer(tiny_dataset, out, config, settings=settings, progress=False, frame="anchor", counterfactual=tiny_dataset)
    data = json.loads((out / CONFIG_FILE).read_text())["data"]
    assert data == {"frame": "anchor", "counterfactual": str(Path(tiny_dataset.root).resolve())}
    with pytest.raises(RunMismatchError, match="data"):
        train_tokenizer(tiny_dataset, out, config, settings=replace(settings, steps=2), progress=False)


def test_a_run_resumes_with_the_other_lovasz_mode_and_records_it(tiny_dataset, tmp_path):
    config, out = _tiny_grid_config(tiny_dataset), tmp_path / "tok"
    settings = replace(TOKENIZER_TRAINING, steps=1, batch_size=1)
    train_tokenizer(tiny_dataset, out, config, settings=settings, progress=False, lovasz="sort")
    assert json.loads((out / CONFIG_FILE).read_text())["lovasz"] == {"mode": "sort", "bins": LOVASZ_BINS}
    # a checkpoint from before the option has no such key
    info = json.loads((out / CONFIG_FILE).read_text())
    del info["lovasz"]
    (out / CONFIG_FILE).write_text(json.dumps(info))
    summary = train_tokenizer(tiny_dataset, out, config, settings=replace(settings, steps=2), progress=False)
    assert summary["step"] == 2 and json.loads((out / CONFIG_FILE).read_text())["lovasz"]["mode"] == "histogram"
    with pytest.raises(ValueError, match="lovasz must be one of"):
        train_tokenizer(tiny_dataset, tmp_path / "x", config, settings=settings, progress=False, lovasz="bucket")
