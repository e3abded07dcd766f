"""A new terrain from a named stretch: refit a bank's gaits on labels the operator completed.

The operator names a stretch the pipeline called unknown ("this was gravel"). Clustering
again without labels would not promise that stretch its own cluster (a few dozen cycles among
thousands: the time-dependent cost gains more by splitting a big terrain), so the retrain is
supervised by what is known at that point: every old training packet keeps the name the
trained bank gives it (its own labels, smoothed over each stretch, ``learning.self_labels``),
the named stretch's packets take the new name, and per gait the same on-line form is fitted
to those labels: the scaler + PCA of ``GaitFeatures`` on all the gait's packets, then

- ``"linear"``: a multinomial logistic regression (softmax weights and biases, the form the
  time-dependent clustering's separator has),
- ``"knn"``: the features and labels themselves (k nearest neighbours),

and the unknown-terrain test refitted on the new classes (the named ground is known now).
Gaits without packets in ``packets`` keep their model unchanged.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np

from pipeline.bank import ClassifierBank, GaitModel, _fit_unknown, _OneCluster
from pipeline.packets import Packet

# Fewest packets of a gait that may define a terrain (a stretch shorter than the thesis's
# decision window of 3 cycles, and a few more, says too little about the ground).
MIN_STRETCH_PACKETS = 5
# Inverse L2 strength of the logistic regression on standardised PCA features: weak (the
# features are few and the labels clean), only so separable classes keep finite weights.
LOGISTIC_C = 10.0


def refit_gaits(bank: ClassifierBank, packets: Sequence[Packet], labels: Sequence[str], *,
                random_state: int = 0) -> ClassifierBank:
    """A copy of ``bank`` whose gaits found in ``packets`` are refitted on ``labels``.

    Parameters
    ----------
    bank : ClassifierBank
        The trained bank (left unchanged).
    packets : sequence of Packet
        Usable packets in time order (old training packets and the named stretch's).
    labels : sequence of str
        The terrain name of each packet.
    random_state : int
        Seed of the logistic regression's solver.

    Returns
    -------
    ClassifierBank
        Class names per gait: the old ones in their order (those still labelled), then new
        names in order of first appearance. Features keep each gait's number of PCA axes.

    Raises
    ------
    ValueError
        Lengths differ, or a gait has no classifier.

    A gait whose packets are all one terrain (a stretch named as the one terrain of a K = 1
    model) becomes one cluster with posterior 1, as ``ClassifierBank.fit`` makes it.
    """
    if len(packets) != len(labels):
        raise ValueError(f"{len(labels)} labels for {len(packets)} packets")
    out = copy.deepcopy(bank)
    for gait in sorted({p.gait for p in packets}):
        old = bank.model(gait)  # KeyError names the gaits that have one
        idx = [i for i, p in enumerate(packets) if p.gait == gait]
        names = [str(labels[i]) for i in idx]
        order = [n for n in old.class_names if n in names]
        order += [n for n in dict.fromkeys(names) if n not in order]
        data = np.stack([packets[i].data for i in idx])
        y = np.array([order.index(n) for n in names], dtype=np.int64)
        out.models[gait] = _refit(old, data, y, order, random_state=random_state)
    return out


def _refit(old: GaitModel, data: np.ndarray, y: np.ndarray, names: list[str], *,
           random_state: int) -> GaitModel:
    # Training only: scikit-learn (see pipeline/bank.py on start-up time).
    from sklearn.linear_model import LogisticRegression

    from pipeline.features import GaitFeatures

    # The same kind of axes as the model being refitted (older models: by variance).
    select = str((old.info or {}).get("axes", "variance"))
    feats = GaitFeatures(old.matrix.shape[1], select=select).fit(data)
    F = feats.transform(data)
    C = len(names)
    coef = intercept = fit_X = fit_labels = None
    if old.kind == "linear" and C == 1:  # one terrain: the bank's one-cluster form
        one = _OneCluster(F, "linear")
        coef, intercept = one.coef_, one.intercept_
    elif old.kind == "linear":
        lr = LogisticRegression(C=LOGISTIC_C, max_iter=2000, random_state=random_state)
        lr.fit(F, y)
        w, b = np.asarray(lr.coef_), np.asarray(lr.intercept_)
        if C == 2:  # binary: one logit difference; as a softmax, class 0's logit is 0
            w = np.vstack([np.zeros_like(w), w])
            b = np.concatenate([[0.0], b])
        coef, intercept = w.T, b
    else:
        fit_X, fit_labels = F, y
    info: dict[str, Any] = {k: v for k, v in old.info.items() if k not in ("k_scan", "cost")}
    info.update({"n_train": int(len(y)), "n_classes": C, "refitted_on_names": True,
                 "explained_variance_ratio": feats.explained_variance_ratio_.tolist(),
                 "train_counts": {n: int(np.sum(y == c)) for c, n in enumerate(names)}})
    unknown, why = _fit_unknown(data, y)
    if why is not None:
        info["unknown_test"] = why
    return GaitModel(gait=old.gait, kind=old.kind, matrix=feats.matrix_, offset=feats.offset_,
                     class_names=list(names), terrains=list(dict.fromkeys(names)), coef=coef,
                     intercept=intercept, fit_X=fit_X, fit_labels=fit_labels, k=old.k,
                     info=info, unknown=unknown)
