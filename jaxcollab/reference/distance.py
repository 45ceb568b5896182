"""Algorithm 1's closest points, through coal (GJK, an independent library): an object
in the base frame B, its coal shape, and the signed distance of the tool sphere to it.

coal is in the test extra, so it is imported at first use, with an error naming it."""

import numpy as np


def _coal():
    """The coal module, or an ImportError that says how to install it."""
    try:
        import coal
    except ImportError as e:
        raise ImportError(
            "jaxcollab.reference needs coal for the distance constraint's objects; "
            "it is in the test extra: pip install 'jaxcollab[test]'"
        ) from e
    return coal


def object_in_base(obj, R_WB, p_WB):
    """The object's geometry in B; world objects are mapped by T_BW = T_WB^-1."""
    obj = {
        k: (np.asarray(v, dtype=float) if k not in ("type", "frame") else v) for k, v in obj.items()
    }
    if obj["frame"] == "base":
        return obj
    assert obj["frame"] == "world", obj["frame"]
    to_B = lambda x: R_WB.T @ (x - p_WB)
    out = dict(obj, frame="base")
    if obj["type"] in ("sphere", "box"):
        out["center"] = to_B(obj["center"])
    if obj["type"] == "box":
        out["R"] = R_WB.T @ obj.get("R", np.eye(3))
    if obj["type"] == "halfspace":  # n.x_W <= off  <=>  (R^T n).x_B <= off - n.p_WB
        out["normal"] = R_WB.T @ obj["normal"]
        out["offset"] = float(obj["offset"] - obj["normal"] @ p_WB)
    if obj["type"] == "capsule":
        out["p0"], out["p1"] = to_B(obj["p0"]), to_B(obj["p1"])
    return out


def coal_shape(obj):
    """coal geometry and its placement in B for an object already expressed in B."""
    coal = _coal()
    R, p = np.eye(3), np.zeros(3)
    if obj["type"] == "sphere":
        shape, p = coal.Sphere(float(obj["radius"])), obj["center"]
    elif obj["type"] == "box":  # coal.Box takes full side lengths
        shape, R, p = coal.Box(*(2.0 * obj["half_size"])), obj.get("R", np.eye(3)), obj["center"]
    elif obj["type"] == "halfspace":  # solid: {x : normal . x <= offset}
        n = obj["normal"] / np.linalg.norm(obj["normal"])
        shape = coal.Halfspace(n, float(obj["offset"]) / np.linalg.norm(obj["normal"]))
    elif obj["type"] == "capsule":  # coal.Capsule(radius, length): segment along local z
        axis = obj["p1"] - obj["p0"]
        length = np.linalg.norm(axis)
        p = 0.5 * (obj["p0"] + obj["p1"])
        if length == 0.0:
            return coal.Sphere(float(obj["radius"])), R, p
        z = axis / length
        x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
        x /= np.linalg.norm(x)
        R = np.column_stack([x, np.cross(z, x), z])
        shape = coal.Capsule(float(obj["radius"]), float(length))
    else:
        raise ValueError(f"unknown object type {obj['type']!r}")
    return shape, np.asarray(R, dtype=float), np.asarray(p, dtype=float)


def sphere_object_distance(center, radius, obj_B):
    """GJK (coal): signed distance, p_obj, p_sphere and the penetration direction n."""
    coal = _coal()
    shape, R, p = coal_shape(obj_B)
    req, res = coal.DistanceRequest(True, 0.0, 0.0), coal.DistanceResult()
    dist = coal.distance(
        coal.Sphere(float(radius)),
        coal.Transform3s(np.eye(3), np.asarray(center, dtype=float)),
        shape,
        coal.Transform3s(R, p),
        req,
        res,
    )
    p_sphere = np.array(res.getNearestPoint1())  # object 1 is the sphere
    p_obj = np.array(res.getNearestPoint2())
    # Direction centre -> object: outside, p_obj is the surface point nearest the centre;
    # inside, coal's p_obj is the nearest surface point (checked in the self-test).
    # With the centre exactly on the surface, fall back on coal's normal (sign irrelevant).
    to_obj = p_obj - center
    n = to_obj / np.linalg.norm(to_obj) if np.linalg.norm(to_obj) > 1e-12 else np.array(res.normal)
    return float(dist), p_obj, p_sphere, n
