"""The proximity matrix: part tags × robot tags, from one or several sweeps."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InputError
from ..tag_sensing.sweep import Sweep
from .methods import DEFAULT_METHOD, ProximityMethod, get_method


@dataclass(frozen=True)
class ProximityMatrix:
    """Distances (smaller = closer) of each object tag to each robot tag.

    Attributes
    ----------
    object_tags : tuple of str, length K
    robot_tags : tuple of str, length N
    distance : ndarray, shape (K, N)
        In the method's own unit (DTW distance, metres, 1 - coherence, ...).
    method : str
    n_sweeps : int
        Sweeps combined into ``distance`` (the method's ``combine``, else the mean).
    left_out : dict
        Object tag → why the method could not place it (``multitrack``: its passes do not
        cross); such tags are not among ``object_tags``.
    covariance : ndarray, shape (K, 2, 2), optional
        Where a method locates the object tags in the robot frame (``multitrack``), the covariance
        of each tag's location, metres² (x, y of the robot frame); None from the other methods.
    robot_left_out : dict
        Robot tag → why the method could not place it (``multitrack``: a tag that is no
        reference, e.g. the hand's when its pose is unknown, whose passes do not cross); such
        tags are not among ``robot_tags``, the distances to the others stand.
    """

    object_tags: tuple[str, ...]
    robot_tags: tuple[str, ...]
    distance: np.ndarray
    method: str
    n_sweeps: int = 1
    left_out: dict = field(default_factory=dict)
    covariance: np.ndarray | None = None
    robot_left_out: dict = field(default_factory=dict)

    def to_list(self, rename: dict[str, str] | None = None) -> list[dict]:
        """The ``proximity`` list of ``rfcompass localize``: ``[{object_tag, robot_tag, distance}]``.

        ``rename`` maps EPCs to other ids (e.g. the catalog's ``H1``, ``P1``).
        """
        r = rename or {}
        return [{"object_tag": r.get(o, o), "robot_tag": r.get(t, t), "distance": float(self.distance[i, j])}
                for i, o in enumerate(self.object_tags) for j, t in enumerate(self.robot_tags)]


def proximity_matrix(sweeps: Sweep | Sequence[Sweep], object_tags: Sequence[str], robot_tags: Sequence[str],
                     method: str | ProximityMethod = DEFAULT_METHOD, **options) -> ProximityMatrix:
    """Distance of every object tag to every robot tag, averaged over the sweeps given.

    Parameters
    ----------
    sweeps : Sweep or sequence of Sweep
        One pass, or several (more passes, other tracks); each must hold every tag named, except
        for a method whose ``partial_sweeps`` is true (``multitrack``): there every tag must be
        in at least one.
    object_tags, robot_tags : sequence of str
        EPCs.
    method : str or ProximityMethod
        A name from :data:`rfcompass.proximity.methods.REGISTRY` (built with ``options``) or a
        ready method object.

    Raises
    ------
    InputError
        A tag missing from a sweep (from every sweep: ``partial_sweeps``), an empty or overlapping
        tag list, an unknown method.
    """
    sweeps = [sweeps] if isinstance(sweeps, Sweep) else list(sweeps)
    if not sweeps:
        raise InputError("proximity needs at least one sweep")
    object_tags, robot_tags = tuple(object_tags), tuple(robot_tags)
    if not object_tags or not robot_tags:
        raise InputError("proximity needs at least one object tag and one robot tag")
    if set(object_tags) & set(robot_tags):
        raise InputError(f"tags listed both as object and robot tags: {sorted(set(object_tags) & set(robot_tags))}")
    m = get_method(method, **options) if isinstance(method, str) else method
    shape = (len(object_tags), len(robot_tags))
    joint = getattr(m, "joint", None)
    if joint is not None:
        if getattr(m, "partial_sweeps", False):  # every tag in at least one sweep
            for e in (*object_tags, *robot_tags):
                if not any(e in sw.epcs for sw in sweeps):
                    sweeps[0].index(e)  # InputError naming the tag (and why the sweep dropped it)
        else:
            for sw in sweeps:
                for e in (*object_tags, *robot_tags):
                    sw.index(e)  # InputError naming the tag and sweep
        d = np.asarray(joint(sweeps, object_tags, robot_tags), dtype=float)
        left = dict(getattr(m, "left_out", None) or {}) if d.shape == shape else {}
        gone = [j for j, e in enumerate(robot_tags) if e in left]
        if gone and len(gone) < len(robot_tags) and np.all(np.isnan(d[:, gone])):
            # robot tags the method could not place (no reference: the hand's, its pose unknown
            # to the caller): the distances to the others stand
            keep = [j for j in range(len(robot_tags)) if j not in gone]
            d, robot_tags = d[:, keep], tuple(robot_tags[j] for j in keep)
            shape = (len(object_tags), len(robot_tags))
        robot_left = {e: left.pop(e) for e in list(left) if e not in object_tags}
        placed = [i for i, e in enumerate(object_tags) if e not in left]
        spread = getattr(m, "spread", None) or {}
        cov = np.array([spread[object_tags[i]] for i in placed], dtype=float) \
            if placed and all(object_tags[i] in spread for i in placed) else None
        if left and placed and np.all(np.isnan(d[[i for i in range(len(object_tags)) if i not in placed]])):
            # the method said which tags it could not place (NaN rows): the others stand
            return ProximityMatrix(tuple(object_tags[i] for i in placed), robot_tags, d[placed], m.name,
                                   len(sweeps), {e: left[e] for e in object_tags if e in left}, cov, robot_left)
        if left and not placed:
            raise InputError(f"method {m.name} could place none of the object tags: "
                             + "; ".join(f"{e}: {why}" for e, why in left.items()))
        if d.shape != shape or not np.all(np.isfinite(d)):
            raise InputError(f"method {m.name} returned an unusable matrix for sweeps "
                             f"{', '.join(sw.sweep_id for sw in sweeps)}")
        return ProximityMatrix(object_tags, robot_tags, d, m.name, len(sweeps), covariance=cov,
                               robot_left_out=robot_left)
    per_sweep = []
    for sw in sweeps:
        orows = np.array([sw.index(e) for e in object_tags])
        rrows = np.array([sw.index(e) for e in robot_tags])
        d = np.asarray(m(sw, orows, rrows), dtype=float)
        if d.shape != shape or not np.all(np.isfinite(d)):
            raise InputError(f"method {m.name} returned an unusable matrix for sweep {sw.sweep_id}")
        per_sweep.append(d)
    combine = getattr(m, "combine", None)
    dist = combine(per_sweep) if combine else np.mean(per_sweep, axis=0)
    return ProximityMatrix(object_tags, robot_tags, dist, m.name, len(sweeps))
