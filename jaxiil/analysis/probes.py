"""A linear probe of the recurrent latent state: can it tell pre- from post-encounter steps?

A logistic regression (`sklearn`) is fitted on the latent states of some episodes and scored on
the states of *other* episodes (`GroupShuffleSplit` by episode): consecutive states of one
episode are nearly identical, so a step-wise split would score memorisation, not a linearly
decodable transition. Classes are weighted to balance, because post-encounter steps usually
outnumber pre-encounter ones and the majority class alone would look accurate.

The probe's normal vector is the discriminative direction; the signed distance of a latent state
to the decision boundary, along that direction, is the projection drawn aligned to the
encounter (Fig. 7B).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import accuracy_score, balanced_accuracy_score, roc_auc_score
from sklearn.model_selection import GroupShuffleSplit
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from jaxiil.analysis.encounters import pre_post_steps
from jaxiil.analysis.records import EpisodeRecords
from jaxiil.errors import InputError


@dataclasses.dataclass(frozen=True)
class ProbeResult:
    """A fitted probe and its held-out scores.

    Attributes:
      accuracy: accuracy on the held-out episodes' steps.
      balanced_accuracy: mean of the per-class recalls on them.
      auc: ROC AUC of the decision value on them.
      chance: accuracy of always answering the held-out majority class.
      direction: (H,) unit normal of the decision boundary in raw latent units (towards post).
      offset: b such that `latents @ direction + offset` is the signed distance to the boundary.
      train_groups, test_groups: episode ids on each side of the split (disjoint).
      n_train, n_test: steps on each side.
    """

    accuracy: float
    balanced_accuracy: float
    auc: float
    chance: float
    direction: np.ndarray
    offset: float
    train_groups: np.ndarray
    test_groups: np.ndarray
    n_train: int
    n_test: int

    def project(self, latents: np.ndarray) -> np.ndarray:
        """(...,) signed distance of latent states (..., H) to the boundary, positive = post."""
        return np.asarray(latents, dtype=np.float64) @ self.direction + self.offset

    def summary(self) -> dict:
        return {
            "accuracy": self.accuracy,
            "balanced_accuracy": self.balanced_accuracy,
            "auc": self.auc,
            "chance": self.chance,
            "n_train_episodes": int(self.train_groups.size),
            "n_test_episodes": int(self.test_groups.size),
            "n_train_steps": self.n_train,
            "n_test_steps": self.n_test,
        }


def fit_probe(
    x: np.ndarray,
    y: np.ndarray,
    groups: np.ndarray,
    *,
    test_fraction: float = 0.3,
    c: float = 1.0,
    seed: int = 0,
) -> ProbeResult:
    """Fit a logistic probe on some groups (episodes) and score it on the others.

    Args:
      x: (N, H) latent states.
      y: (N,) 0 (pre) or 1 (post).
      groups: (N,) episode id of each state.
      test_fraction: share of *episodes* held out.
      c: inverse L2 regularisation strength of the logistic regression.
      seed: split seed.

    Returns:
      The `ProbeResult`.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y).astype(np.int64)
    groups = np.asarray(groups)
    if x.ndim != 2 or x.shape[1] < 1:
        raise InputError(f"probe: latents must be (N, H) with H >= 1, got shape {x.shape}")
    n_groups = np.unique(groups).size
    if n_groups < 4:
        raise InputError(
            f"probe: need at least 4 episodes with an encounter to split, got {n_groups}"
        )
    splitter = GroupShuffleSplit(n_splits=1, test_size=test_fraction, random_state=seed)
    train, test = next(splitter.split(x, y, groups))
    for name, idx in (("training", train), ("held-out", test)):
        if np.unique(y[idx]).size < 2:
            raise InputError(f"probe: the {name} episodes hold only one class (pre or post)")
    model = make_pipeline(
        StandardScaler(),
        LogisticRegression(C=c, class_weight="balanced", max_iter=2000),
    )
    model.fit(x[train], y[train])
    pred = model.predict(x[test])
    score = model.decision_function(x[test])
    scaler, logit = model[0], model[1]
    # fold the standardisation into the weights so the direction lives in raw latent units
    w = logit.coef_[0] / scaler.scale_
    b = float(logit.intercept_[0] - np.sum(logit.coef_[0] * scaler.mean_ / scaler.scale_))
    norm = float(np.linalg.norm(w))
    majority = max(np.mean(y[test]), 1 - np.mean(y[test]))
    return ProbeResult(
        accuracy=float(accuracy_score(y[test], pred)),
        balanced_accuracy=float(balanced_accuracy_score(y[test], pred)),
        auc=float(roc_auc_score(y[test], score)),
        chance=float(majority),
        direction=w / norm if norm > 0 else w,
        offset=b / norm if norm > 0 else b,
        train_groups=np.unique(groups[train]),
        test_groups=np.unique(groups[test]),
        n_train=int(train.size),
        n_test=int(test.size),
    )


def probe_records(
    records: EpisodeRecords,
    *,
    window: int | None = None,
    test_fraction: float = 0.3,
    max_samples: int | None = 100_000,
    seed: int = 0,
) -> ProbeResult:
    """Fit the pre/post probe on the latents of the encountered episodes of `records`.

    Args:
      records: episodes with latents (H ≥ 1).
      window: use only the `window` steps on each side of the encounter; all steps if None.
      test_fraction: share of episodes held out.
      max_samples: at most this many steps, drawn uniformly without replacement (a full
        evaluation holds ~10^6 steps of 512 latents, gigabytes for a linear probe that is well
        determined by far fewer); None uses all.
      seed: split and subsampling seed.
    """
    if records.latent_dim == 0:
        raise InputError(
            f"probe: policy {records.meta['policy']!r} recorded no latent state (H = 0)"
        )
    pre, post = pre_post_steps(records, window)
    e = np.concatenate([np.nonzero(pre)[0], np.nonzero(post)[0]])
    k = np.concatenate([np.nonzero(pre)[1], np.nonzero(post)[1]])
    y = np.concatenate([np.zeros(int(pre.sum())), np.ones(int(post.sum()))])
    if max_samples is not None and e.size > max_samples:
        keep = np.sort(np.random.default_rng(seed).choice(e.size, max_samples, replace=False))
        e, k, y = e[keep], k[keep], y[keep]
    return fit_probe(records.latents[e, k], y, e, test_fraction=test_fraction, seed=seed)
