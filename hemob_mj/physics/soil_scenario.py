"""Where a scenario sets Bekker–Wong soils (docs/reference/files.md, [soil]): the course's ``[soil]``
table, its ``[[segment]]``s, ``[[patch]]``es and the classes of ``[terrain.classes]``, each by
a named soil (:data:`hemob_mj.physics.soil_catalog.SOILS`), explicit Bekker parameters, or a named
soil with some parameters replaced. Resolved and checked here, ValueError naming the key
(:mod:`hemob_mj.physics.terrain` raises it as its ScenarioError).

Precedence at a wheel (:func:`hemob_mj.engine.soil_params.soil_row`): a patch's soil over a class's,
a class's over a segment's, a segment's over the course's. μ_px, k and f_r act where the law
is Eq. 15. The patches' and the classes' soils are one map on the terrain grid (its index at
each node: the patches' in order, then the classes' by class value)."""
from __future__ import annotations

from hemob_mj.inputs.soil_keys import SOIL_KEYS
from hemob_mj.physics.cone_index import SOIL_TYPES, ConeSoil
from hemob_mj.physics.soil_law import MAX_SOIL_SEGMENTS, MAX_SOILS, Soil
from hemob_mj.physics.soil_catalog import SOILS


def soil_from(name: str | None, given: dict, key: str, name_key: str, tire_width: float | None,
              source: str) -> Soil:
    """The named soil ``name`` with the parameters ``given`` (by key of :data:`SOIL_KEYS`)
    replacing its own, or ``given`` alone (then all six); ValueError naming ``key`` + the
    field (``name_key`` for the name): an unknown name, a value missing, or (with the tire
    width b) k_c/b + k_φ ≤ 0. The ranges of n, c, φ and K are the keys' own
    (:class:`hemob_mj.inputs.soil_keys.BekkerValues`)."""
    if name is not None and name not in SOILS:
        raise ValueError(f"{key}{name_key}: unknown soil {name!r}; known: {', '.join(SOILS)}"[:400])
    base = SOILS.get(name)
    if base is not None and not given:
        soil = base
    else:
        vals = {}
        for k in SOIL_KEYS:
            v = given.get(k)
            if v is None and base is None:
                raise ValueError(f"{key}{k}: required without a named soil (`{name_key}`)")
            vals[k] = float(v if v is not None else getattr(base, k))
        soil = Soil(**vals, source=source)
    if tire_width is not None and not soil.k_c / tire_width + soil.k_phi > 0.0:
        raise ValueError(f"{key}k_phi: k_c/b + k_phi = {soil.k_c / tire_width + soil.k_phi:g} "
                         f"must be > 0 (tire width b = {tire_width:g} m)")
    return soil


def cone_from(given: dict, bekker: list[str], key: str, source: str) -> ConeSoil:
    """The cone-index soil of the keys ``given`` (:data:`hemob_mj.inputs.soil_keys.CONE_KEYS`;
    ``bekker``: the Bekker–Wong keys given beside them, refused): ValueError naming ``key`` + the field."""
    if bekker:
        raise ValueError(f"{key}{bekker[0]}: a Bekker–Wong key beside the cone-index law's ci/rci "
                         f"(a soil is one law's: Bekker–Wong's soil, n, k_c, k_phi, c, phi, K or ci/rci, soil_type)")
    if "ci" in given and "rci" in given:
        raise ValueError(f"{key}rci: give ci or rci, not both (the law takes one cone index)")
    if "ci" not in given and "rci" not in given:
        raise ValueError(f"{key}ci: required by the cone-index law (the cone index, kPa; or rci)")
    st = given.get("soil_type", "fine")
    if st not in SOIL_TYPES:
        raise ValueError(f"{key}soil_type: {st!r} is not supported yet (the cone-index law runs "
                         f"fine-grained soil only: soil_type = \"fine\")")
    which = "ci" if "ci" in given else "rci"
    return ConeSoil(float(given[which]), st, which, source)


def place_soil(place, key: str, tire_width: float | None, source: str):
    """The soil a segment, patch or class (``place``, its :class:`SoilKeys`) sets: a cone-index
    soil where it gives ci/rci/soil_type, else a Bekker–Wong one (:func:`soil_from`)."""
    cone = place.cone_given()
    if cone:
        bekker = (["soil"] if place.soil is not None else []) + list(place.bekker_given())
        return cone_from(cone, bekker, key, "the cone index in the scenario file")
    return soil_from(place.soil, place.bekker_given(), key, "soil", tire_width, source)


def course_soil(sc, tire_width: float | None, where: str = ""):
    """The scenario's ``[soil]`` soil for the Bekker–Wong or the cone-index law, or None for
    Eq. 15 (a soil key given with another law is refused, naming it)."""
    t = sc.soil
    bekker = [k for k in ("preset",) + SOIL_KEYS if getattr(t, k) is not None]
    cone = t.cone_given()
    if t.law == "cone-index":
        return cone_from(cone, bekker, f"{where}soil.", "the scenario's [soil] table")
    if cone:
        raise ValueError(f"{where}soil.{next(iter(cone))}: needs law = \"cone-index\" (the law is {t.law})")
    if t.law == "eq15":
        if bekker:
            raise ValueError(f"{where}soil.{bekker[0]}: needs law = \"bekker-wong\" (the law is eq15)")
        return None
    return soil_from(t.preset, t.bekker_given(), f"{where}soil.", "preset", tire_width,
                     "the scenario's [soil] table")


def soil_places(sc, presets: dict) -> list[tuple]:
    """(kind, key prefix, place) of each segment, patch and class (by class value) that sets a
    soil; a class's place is (class value, its :class:`hemob_mj.inputs.classes.ClassValues`)."""
    out = [("segment", f"segment[{i}].", seg) for i, seg in enumerate(sc.segment) if seg.sets_soil()]
    out += [("patch", f"patch[{i}].", pt) for i, pt in enumerate(sc.patch) if pt.sets_soil()]
    if sc.terrain is not None and sc.terrain.classes is not None:
        rows = sc.terrain.classes.rows(presets, SOILS)
        out += [("class", f"terrain.classes.map.{c}.", (c, rows[c])) for c in sorted(rows)
                if not isinstance(rows[c], tuple)]
    return out


def soils(sc, presets: dict, tire_width: float | None, where: str = ""):
    """(the course's soil or None, [(x0, x1, track, soil) of each segment setting one], [the
    soil of each patch setting one], [(class value, soil) of each class setting one]), all
    checked; at most MAX_SOIL_SEGMENTS segments, as many patches and classes together (they
    share the soil map's table), of at most MAX_SOILS different soils."""
    course = course_soil(sc, tire_width, where)
    found = {"segment": [], "patch": [], "class": []}
    distinct = [] if course is None else [course]
    for kind, key, place in soil_places(sc, presets):
        cls, place = place if kind == "class" else (None, place)
        key = f"{where}{key}"
        soil = place_soil(place, key, tire_width, "Bekker values in the scenario file")
        if soil not in distinct:
            distinct.append(soil)
        full = len(found["segment"]) if kind == "segment" else len(found["patch"]) + len(found["class"])
        if full == MAX_SOIL_SEGMENTS or len(distinct) > MAX_SOILS:
            raise ValueError(f"{key}soil: at most {MAX_SOIL_SEGMENTS} segments, and {MAX_SOIL_SEGMENTS} "
                             f"patches and classes, may set a soil, of at most {MAX_SOILS} different "
                             f"soils in a scenario")
        found[kind].append((place.x0, place.x1, place.track, soil) if kind == "segment" else
                           (cls, soil) if kind == "class" else soil)
    return course, found["segment"], found["patch"], found["class"]


def class_soils_index(sc, presets: dict) -> dict[int, int]:
    """Class value → its index on the soil map for each class that sets a soil (after the
    patches' indices)."""
    _, _, pats, classes = soils(sc, presets, None)
    return {c: len(pats) + m for m, (c, _) in enumerate(classes)}

