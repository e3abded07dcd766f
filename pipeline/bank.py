"""The classifier bank: one terrain classifier per gait (thesis Fig 5-2, Algorithm 1 l. 2-6).

Data walked with a different gait land elsewhere in feature space, so each gait gets its own
``GaitFeatures`` (scaler + PCA), its own ``TimeDependentClustering`` and its own cluster ->
terrain names (from true labels of the training run, Hungarian matching).

After ``fit`` only plain arrays are kept for the on-line path: the scaler and PCA folded into
one (390, Nf) matrix, and the classifier as either softmax weights (linear) or the training
features with their labels (kNN). ``classify`` is then a few small numpy operations per
packet, with no scikit-learn call. ``to_dict`` / ``from_dict`` give a JSON-able form (plain
lists; the backend writes the file) and ``model_hash`` a digest of it.

A packet walked with a gait that has no classifier raises ``KeyError`` (message lists the
gaits that have one); check ``has_gait`` first when that is a normal case.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from pipeline.clustering.choose_k import K_MAX, choose_k
from pipeline.config import CLASSIFIERS
from pipeline.identify.unknown import UnknownTest, fit_unknown_test
from pipeline.packets import Packet, run_groups
from pipeline.windows import PACKET_WORDS

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

# Start-up time: the on-line path (a stored model classifying packets) is plain numpy. What
# only training needs (scikit-learn, scipy.optimize: ~2 s of imports here) is imported inside
# ``_fit_gait``, and scipy.spatial (~0.6 s) only where a kNN model builds its KD-tree, so
# `gaitwise serve` on a trained model never loads them.

FORMAT = "gaitwise.classifier_bank"
# 2: each gait may carry its unknown-terrain test ("unknown"); version 1 files still load,
# without it (``ClassifierBank.notes`` says so).
VERSION = 2
READABLE_VERSIONS = (1, 2)
UNNAMED = "terrain {}"  # an unlabelled cluster's name, numbered from 1 by first appearance
# (done, total, gait): done counts gaits, fractional while one is being fitted (after each
# K of the unlabelled K scan), so a progress bar moves during a long gait too.
ProgressFn = Callable[[float, int, str], None]


@dataclass
class GaitModel:
    """Everything the on-line path needs for one gait (plain arrays).

    ``class_names[c]`` names cluster c; ``terrains`` are the distinct names in output order.
    """

    gait: str
    kind: str
    matrix: NDArray[np.float64]        # (d, Nf): features = x @ matrix - offset
    offset: NDArray[np.float64]        # (Nf,)
    class_names: list[str]
    terrains: list[str]
    coef: NDArray[np.float64] | None = None        # linear: (Nf, C)
    intercept: NDArray[np.float64] | None = None   # linear: (C,)
    fit_X: NDArray[np.float64] | None = None       # knn: (n, Nf)
    fit_labels: NDArray[np.int64] | None = None    # knn: (n,)
    k: int = 3
    info: dict[str, Any] = field(default_factory=dict)
    unknown: UnknownTest | None = None  # the reject test (pipeline/identify/unknown.py)

    def __post_init__(self) -> None:
        # C-contiguous float arrays whatever their origin (a fitted PCA's transposed view, or
        # lists from JSON), so a saved and reloaded model computes bit for bit the same.
        for name in ("matrix", "offset", "coef", "intercept", "fit_X"):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, np.ascontiguousarray(value, dtype=np.float64))
        self._projection = (self.matrix, self.offset)  # one object, for live_test
        self._to_terrain = np.zeros((len(self.class_names), len(self.terrains)))
        for c, name in enumerate(self.class_names):
            self._to_terrain[c, self.terrains.index(name)] = 1.0
        # Built now, not on the first packet: on line every packet has the same budget.
        self._tree: cKDTree | None = None
        if self.fit_X is not None:
            self.tree()

    def rename(self, cluster: int, name: str) -> str:
        """Name cluster ``cluster``; returns its old name. ValueError if the index is out of
        range or ``name`` already names another cluster of this gait."""
        if not 0 <= cluster < len(self.class_names):
            raise ValueError(f"gait {self.gait!r} has clusters 0..{len(self.class_names) - 1}, "
                             f"not {cluster}")
        old = self.class_names[cluster]
        for c, other in enumerate(self.class_names):
            if c != cluster and other == name:
                raise ValueError(f"{name!r} already names another cluster of gait "
                                 f"{self.gait!r} (cluster {c + 1} of {len(self.class_names)})")
        self.class_names[cluster] = name
        self.terrains = list(dict.fromkeys(self.class_names))
        self.__post_init__()
        return old

    def tree(self) -> cKDTree:
        """KD-tree over the kNN training features, built on first use."""
        if self._tree is None:
            assert self.fit_X is not None
            from scipy.spatial import cKDTree  # kNN models only (see the imports above)

            self._tree = cKDTree(self.fit_X)
        return self._tree

    def class_posteriors(self, F: NDArray[np.float64]) -> NDArray[np.float64]:
        """Cluster posteriors for features F, shape (n, Nf) -> (n, C)."""
        if self.kind == "linear":
            assert self.coef is not None and self.intercept is not None
            Z = F @ self.coef + self.intercept
            E = np.exp(Z - Z.max(axis=1, keepdims=True))
            out: NDArray[np.float64] = E / E.sum(axis=1, keepdims=True)
            return out
        assert self.fit_X is not None and self.fit_labels is not None
        k = min(self.k, self.fit_X.shape[0])
        _, idx = self.tree().query(F, k=k)
        idx = np.asarray(idx).reshape(F.shape[0], k)
        onehot = np.eye(len(self.class_names))[self.fit_labels]
        res: NDArray[np.float64] = onehot[idx].mean(axis=1)
        return res


class _OneCluster:
    """A gait's classifier when its packets are one terrain (K = 1: ``choose_k`` found no two
    stretches of ground, or ``n_classes=1``): every packet is cluster 0, with posterior 1.
    The time-dependency cost has no value for one class (its variance is 0), so none is
    fitted: the linear separator is one all-zero column, the kNN labels all 0, and
    ``cost_`` is None."""

    def __init__(self, F: NDArray[np.float64], classifier: str) -> None:
        n, nf = F.shape
        self.labels_ = np.zeros(n, dtype=np.int64)
        self.cost_: float | None = None
        if classifier == "linear":
            self.coef_ = np.zeros((nf, 1))
            self.intercept_ = np.zeros(1)
        else:
            self.fit_X_ = np.array(F, dtype=np.float64)
            self.fit_labels_ = self.labels_.copy()


def packets_needed(n_classes: int | None, *, classifier: str = "linear", k: int = 3,
                   min_packets: int = 20) -> int:
    """Fewest usable packets a gait needs to be clustered into ``n_classes`` (None or < 2:
    counted as 2): 3 per class at least, ``min_packets``, and k + 2 for kNN."""
    c = n_classes if n_classes is not None else 2
    return max(min_packets, 3 * max(c, 2), k + 2 if classifier == "knn" else 0)


class ClassifierBank:
    """Per-gait terrain classifiers. Build with ``ClassifierBank().fit(...)`` or ``from_dict``."""

    def __init__(self) -> None:
        self.models: dict[str, GaitModel] = {}
        self.skipped: dict[str, str] = {}
        # What a reader should know about this bank (e.g. an old file without the
        # unknown-terrain test).
        self.notes: list[str] = []

    # -- training --------------------------------------------------------------------------

    def fit(
        self,
        packets: Sequence[Packet],
        *,
        terrain_labels: Sequence[str] | None = None,
        classifier: str = "linear",
        n_classes: int | None = None,
        random_state: int = 0,
        progress: ProgressFn | None = None,
        n_components: int = 2,
        k: int = 3,
        n_restarts: int | None = None,
        min_packets: int = 20,
        select: str = "variance",
    ) -> ClassifierBank:
        """Train one classifier per gait found in ``packets`` (time order, unusable skipped).

        Parameters
        ----------
        packets : sequence of Packet
            Training packets in the order they were walked (runs are split where cycles are
            not back to back, see ``pipeline.packets.run_groups``).
        terrain_labels : sequence of str, optional
            True terrain per packet; used only to name clusters afterwards. Without them
            clusters are named ``"terrain 1"``, ... in order of first appearance.
        classifier : {"linear", "knn"}
        n_classes : int, optional
            Clusters per gait; default: the number of distinct terrains walked with it, or,
            without labels, chosen per gait by ``pipeline.clustering.choose_k`` (the scan is
            kept in ``model(gait).info["k_scan"]``).
        random_state : int
            Seed; gait i uses ``random_state + i`` in sorted gait order.
        progress : callable(done, total, gait), optional
            Called after each gait (``done`` = gaits done), and while an unlabelled gait
            scans K, after each K (``done`` fractional).
        n_components, k, n_restarts
            Passed to ``GaitFeatures`` and ``TimeDependentClustering`` (Nf, kNN k, starts).
        min_packets : int
            Gaits with fewer usable packets are skipped (listed in ``skipped``).
        select : {"variance", "persistence"}
            Which principal axes ``GaitFeatures`` keeps: the largest by variance (the thesis)
            or the most persistent in time order within runs (``pipeline.features``).

        Raises
        ------
        ValueError
            Bad arguments, or no gait could be trained (the message says why for each).
        """
        if classifier not in CLASSIFIERS:
            raise ValueError(f"classifier must be one of {list(CLASSIFIERS)}, got {classifier!r}")
        if len(packets) == 0:
            raise ValueError("no packets to train on")
        if terrain_labels is not None and len(terrain_labels) != len(packets):
            raise ValueError(f"terrain_labels has {len(terrain_labels)} entries for "
                             f"{len(packets)} packets")
        if n_classes is not None and n_classes < 1:
            raise ValueError(f"n_classes must be >= 1, got {n_classes}")
        self.models, self.skipped = {}, {}
        gaits = sorted({p.gait for p in packets})
        for i, gait in enumerate(gaits):
            idx = [j for j, p in enumerate(packets) if p.gait == gait and p.usable]
            labels = None if terrain_labels is None else [str(terrain_labels[j]) for j in idx]
            def tick(fraction: float, i: int = i, gait: str = gait) -> None:
                if progress is not None:
                    progress(i + min(max(fraction, 0.0), 0.99), len(gaits), gait)

            reason = self._fit_gait(
                gait, [packets[j] for j in idx], labels, classifier=classifier,
                n_classes=n_classes, seed=random_state + i, n_components=n_components, k=k,
                n_restarts=n_restarts, min_packets=min_packets, select=select, tick=tick)
            if reason is not None:
                self.skipped[gait] = reason
            if progress is not None:
                progress(i + 1, len(gaits), gait)
        if not self.models:
            raise ValueError("no gait could be trained: " + "; ".join(
                f"gait {g}: {r}" for g, r in self.skipped.items()))
        return self

    def _fit_gait(self, gait: str, packets: list[Packet], labels: list[str] | None, *,
                  classifier: str, n_classes: int | None, seed: int, n_components: int,
                  k: int, n_restarts: int | None, min_packets: int, select: str = "variance",
                  tick: Callable[[float], None] | None = None) -> str | None:
        terrains_seen = sorted(set(labels)) if labels is not None else []
        C = n_classes if n_classes is not None else len(terrains_seen)
        # Enough cycles for the clustering: 3 per class at least, and min_packets.
        need = packets_needed(C, classifier=classifier, k=k, min_packets=min_packets)
        # the packets' own word in the reasons (a window packet is no leg cycle)
        unit = PACKET_WORDS.get(packets[0].kind, "cycles") if packets else "cycles"
        if len(packets) < need:
            what = "1 terrain" if C == 1 else f"{C} terrains" if C >= 2 else "2 terrains"
            return f"{len(packets)} usable {unit}, needs at least {need} (for {what})"
        if labels is not None and len(terrains_seen) < 2 and n_classes is None:
            return f"walked on one terrain only ({terrains_seen}): nothing to tell apart"
        # Training only (see the imports above).
        from pipeline.clustering.estimator import TimeDependentClustering
        from pipeline.clustering.naming import name_clusters
        from pipeline.features import AXES_SCALING, GaitFeatures

        data = np.stack([p.data for p in packets])
        flat = data.reshape(len(data), -1)
        if not np.any(np.ptp(flat, axis=0) > 1e-12):
            return (f"its {len(packets)} {unit} are all identical (constant signals): "
                    "nothing to cluster; check the sensors")
        groups = run_groups(packets)
        feats = GaitFeatures(n_components, select=select).fit(data, groups=groups)
        F = feats.transform(data)
        fitted: dict[int, TimeDependentClustering] = {}

        def fit(c: int) -> NDArray[np.int64]:
            m = TimeDependentClustering(c, classifier=classifier, k=k, n_restarts=n_restarts,
                                        random_state=seed, scaling=AXES_SCALING
                                        ).fit(F, groups=groups)
            fitted[c] = m
            if tick is not None and k_scan_max:
                tick(len(fitted) / k_scan_max)
            out: NDArray[np.int64] = m.labels_
            return out

        k_scan = None
        k_scan_max = 0
        if C < 1:  # unlabelled, K from the data
            k_max = min(K_MAX, len(packets) // max(3, min_packets // 2))
            k_scan_max = max(k_max, 2) - 1  # fits of K = 2..k_max
            C, scores = choose_k(fit, groups, k_max=max(k_max, 2))
            k_scan = [s.to_dict() for s in scores]
        model: Any
        if C == 1:
            model = _OneCluster(F, classifier)
        else:
            model = fitted[C] if C in fitted else TimeDependentClustering(
                C, classifier=classifier, k=k, n_restarts=n_restarts,
                random_state=seed, scaling=AXES_SCALING).fit(F, groups=groups)
        if labels is not None:
            mapping = name_clusters(model.labels_, labels)
            names = [str(mapping.get(c, f"class_{c}")) for c in range(C)]
        else:
            names = [UNNAMED.format(c + 1) for c in range(C)]
        terrains = list(dict.fromkeys(names))
        info: dict[str, Any] = {
            "n_train": len(packets), "axes": select,
            "cost": None if model.cost_ is None else float(model.cost_),
            "explained_variance_ratio": feats.explained_variance_ratio_.tolist(),
            "n_classes": C,
        }
        if k_scan is not None:
            info["k_scan"] = k_scan
        unknown, why = _fit_unknown(data, model.labels_)
        if why is not None:
            info["unknown_test"] = why
        if labels is not None:
            named = [names[c] for c in model.labels_]
            info["train_accuracy"] = float(np.mean([a == b for a, b in zip(named, labels,
                                                                           strict=True)]))
        weight = getattr(model, "x_weight_", None)
        if classifier == "knn" and weight is not None and not np.all(weight == 1.0):
            # GaitModel's kNN looks up unweighted features among fit_X_: only a common
            # scale (AXES_SCALING) leaves the training samples as they are
            raise RuntimeError(f"the bank's kNN needs scaling='common', the estimator "
                               f"weighed its features {weight}")
        self.models[gait] = GaitModel(
            gait=gait, kind=classifier, matrix=feats.matrix_, offset=feats.offset_,
            class_names=names, terrains=terrains,
            coef=getattr(model, "coef_", None), intercept=getattr(model, "intercept_", None),
            fit_X=getattr(model, "fit_X_", None), fit_labels=getattr(model, "fit_labels_", None),
            k=k, info=info, unknown=unknown)
        return None

    # -- on-line ---------------------------------------------------------------------------

    @property
    def gaits(self) -> list[str]:
        """Gaits that have a classifier."""
        return sorted(self.models)

    def has_gait(self, gait: str) -> bool:
        return gait in self.models

    def model(self, gait: str) -> GaitModel:
        try:
            return self.models[gait]
        except KeyError:
            raise KeyError(f"no classifier for gait {gait!r}; gaits with one: "
                           f"{self.gaits}") from None

    def classify(self, packet: Packet) -> tuple[tuple[float, ...], dict[str, float], str]:
        """Features, terrain posteriors and the most probable terrain of one packet.

        Raises KeyError if ``packet.gait`` has no classifier, ValueError if the data are not
        finite or have the wrong size.
        """
        m = self.model(packet.gait)
        x = packet.data.reshape(-1)
        if x.shape[0] != m.matrix.shape[0]:
            raise ValueError(f"packet has {x.shape[0]} values, the {packet.gait!r} classifier "
                             f"expects {m.matrix.shape[0]}")
        return self._posteriors(m, x @ m.matrix - m.offset)

    def classify_features(self, gait: str, f: NDArray[np.float64],
                          values: Sequence[float] | None = None
                          ) -> tuple[tuple[float, ...], dict[str, float], str]:
        """``classify`` of a packet whose features ``f`` = x @ matrix - offset (shape (Nf,))
        were computed elsewhere: the engine's unknown-terrain test reads the packet in one
        product with the classifier's projection (``ShiftStretch.project``), and calls this
        instead of ``classify``. ``values``: the same features as Python floats, if at hand
        (the product's list has them)."""
        return self._posteriors(self.model(gait), f, values)

    @staticmethod
    def _posteriors(m: GaitModel, f: NDArray[np.float64], values: Sequence[float] | None = None
                    ) -> tuple[tuple[float, ...], dict[str, float], str]:
        if values is None:
            if not np.isfinite(f).all():
                raise ValueError("packet data contain NaN or Inf; classify usable packets only")
            values = f.tolist()
        elif not all(map(math.isfinite, values)):
            raise ValueError("packet data contain NaN or Inf; classify usable packets only")
        if m.kind == "linear":
            assert m.coef is not None and m.intercept is not None
            z = f @ m.coef + m.intercept
            e = np.exp(z - z.max())
            p = e / e.sum()
        else:
            assert m.fit_labels is not None
            k = min(m.k, m.fit_labels.shape[0])
            _, nearest = m.tree().query(f, k=k)
            p = np.bincount(m.fit_labels[np.atleast_1d(nearest)],
                            minlength=len(m.class_names)) / k
        q = p @ m._to_terrain
        post = dict(zip(m.terrains, q.tolist(), strict=True))
        return tuple(values), post, m.terrains[int(np.argmax(q))]

    def has_unknown_test(self, gait: str) -> bool:
        """Whether ``gait``'s classifier carries an unknown-terrain test."""
        m = self.models.get(gait)
        return m is not None and m.unknown is not None

    def unknown_test(self, gait: str) -> UnknownTest | None:
        """``gait``'s unknown-terrain test (None: no classifier or no test for it)."""
        m = self.models.get(gait)
        return None if m is None else m.unknown

    def live_test(self, gait: str
                  ) -> tuple[UnknownTest, tuple[NDArray[np.float64], NDArray[np.float64]]] | None:
        """``gait``'s unknown-terrain test and its classifier's projection (matrix, offset), in
        one lookup: the engine's on-line step computes the test's product and the classifier's
        features in one (``ShiftStretch.project``, then ``classify_features``). None: no
        classifier or no test for it."""
        m = self.models.get(gait)
        if m is None or m.unknown is None:
            return None
        return m.unknown, m._projection

    def novelty(self, packet: Packet) -> tuple[float, float] | None:
        """(score, threshold) of the unknown-terrain test for one packet, or None if its
        gait's model has no test (an old model file). ``score > threshold`` flags it."""
        m = self.models.get(packet.gait)
        if m is None:
            m = self.model(packet.gait)  # raises KeyError naming the gaits
        test = m.unknown
        if test is None:
            return None
        return test.score(packet.data.reshape(-1)), test.threshold

    def classify_batch(self, gait: str, data: NDArray[np.float64]) -> tuple[
            NDArray[np.float64], NDArray[np.float64], list[str]]:
        """Many packets of one gait, data shape (n, 13, m).

        Returns features (n, Nf), terrain posteriors (n, T) in ``model(gait).terrains`` order,
        and the most probable terrain of each.
        """
        m = self.model(gait)
        X = np.asarray(data, dtype=np.float64).reshape(len(data), -1)
        F = X @ m.matrix - m.offset
        Q = m.class_posteriors(F) @ m._to_terrain
        return F, Q, [m.terrains[i] for i in np.argmax(Q, axis=1)]

    # -- serialisation ---------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able form (lists, floats, strings)."""
        gaits: dict[str, Any] = {}
        for g, m in sorted(self.models.items()):
            entry: dict[str, Any] = {
                "kind": m.kind, "matrix": m.matrix.tolist(), "offset": m.offset.tolist(),
                "class_names": list(m.class_names), "terrains": list(m.terrains), "k": m.k,
                "info": dict(m.info),
            }
            if m.kind == "linear":
                assert m.coef is not None and m.intercept is not None
                entry["coef"] = m.coef.tolist()
                entry["intercept"] = m.intercept.tolist()
            else:
                assert m.fit_X is not None and m.fit_labels is not None
                entry["fit_X"] = m.fit_X.tolist()
                entry["fit_labels"] = m.fit_labels.tolist()
            if m.unknown is not None:
                entry["unknown"] = m.unknown.to_dict()
            gaits[g] = entry
        return {"format": FORMAT, "version": VERSION, "gaits": gaits,
                "skipped": dict(self.skipped)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ClassifierBank:
        """Inverse of ``to_dict``; ValueError if the dict is not a bank of this version."""
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise ValueError(f"not a classifier bank: 'format' must be {FORMAT!r}")
        version = d.get("version")
        if version not in READABLE_VERSIONS:
            raise ValueError(f"classifier bank version {version!r} is not supported "
                             f"(this code reads versions {list(READABLE_VERSIONS)})")
        bank = cls()
        try:
            for g, e in d["gaits"].items():
                kind = e["kind"]
                if kind not in CLASSIFIERS:
                    raise ValueError(f"gait {g!r}: unknown classifier kind {kind!r}")
                bank.models[g] = GaitModel(
                    gait=g, kind=kind, matrix=np.asarray(e["matrix"], dtype=np.float64),
                    offset=np.asarray(e["offset"], dtype=np.float64),
                    class_names=[str(s) for s in e["class_names"]],
                    terrains=[str(s) for s in e["terrains"]],
                    coef=np.asarray(e["coef"], dtype=np.float64) if kind == "linear" else None,
                    intercept=(np.asarray(e["intercept"], dtype=np.float64)
                               if kind == "linear" else None),
                    fit_X=np.asarray(e["fit_X"], dtype=np.float64) if kind == "knn" else None,
                    fit_labels=(np.asarray(e["fit_labels"], dtype=np.int64)
                                if kind == "knn" else None),
                    k=int(e.get("k", 3)), info=dict(e.get("info", {})),
                    unknown=(UnknownTest.from_dict(e["unknown"]) if e.get("unknown")
                             else None))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"malformed classifier bank: missing or bad field {exc}") from None
        bank.skipped = dict(d.get("skipped", {}))
        if version == 1:
            bank.notes.append(
                "model file format 1 has no unknown-terrain test: every packet is named one "
                "of the trained terrains; retrain (`gaitwise train`) to get the reject option")
        else:
            missing = [g for g, m in sorted(bank.models.items()) if m.unknown is None]
            if missing:
                bank.notes.append(f"no unknown-terrain test for gait(s) {missing}")
        return bank

    def model_hash(self) -> str:
        """SHA-256 (hex) of the canonical JSON of ``to_dict()``: same model, same hash."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def _fit_unknown(data: NDArray[np.float64], labels: Any) -> tuple[UnknownTest | None, str | None]:
    """The gait's unknown-terrain test from its training packets and cluster labels, or None
    and why it could not be fitted (the bank still works, without the reject option)."""
    try:
        return fit_unknown_test(data, np.asarray(labels)), None
    except (ValueError, np.linalg.LinAlgError) as exc:
        return None, f"no unknown-terrain test: {exc}"
