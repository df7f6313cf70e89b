"""What every BRDF model provides: a parameter schema, a packed vector for its
OpenCL kernel, and a float64 NumPy reference (the oracle the kernel is tested
against).

A model is one file here (reference + schema), one file in kernels/ (the
kernel function ``kescl_brdf``), its example in examples/ and its section in
formats/model.md; :data:`kescl.models.MODELS` finds it (docs/architecture.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from kescl.errors import KesclError


@dataclass(frozen=True)
class Param:
    """One named parameter: ``size`` 1 (scalar), 3 (RGB) or 0 (a variable-length curve);
    or a choice among names (:meth:`choice`: ``choices`` set, no bounds, never a free coordinate)."""

    name: str
    size: int
    lo: float
    hi: float
    default: Any
    doc: str
    fit: bool = True  # a free parameter of the generic (free-mode) fitter
    choices: tuple[str, ...] = ()

    @classmethod
    def choice(cls, name: str, choices: tuple[str, ...], default: str, doc: str) -> "Param":
        return cls(name, 1, math.nan, math.nan, default, doc, fit=False, choices=tuple(choices))


def roughness_pair(what: str) -> tuple[Param, Param]:
    """alpha_x, alpha_y: the widths of a microfacet-style lobe along the weft (x) and the warp (y)."""
    return (Param("alpha_x", 1, 1e-3, 1.0, 0.2, f"{what} along the weft (x)"),
            Param("alpha_y", 1, 1e-3, 1.0, 0.5, f"{what} along the warp (y)"))


class Model:
    """Base class: subclasses set the class attributes and implement pack() and reference()."""

    name: ClassVar[str]
    kernel_file: ClassVar[str]
    kernel_headers: ClassVar[tuple[str, ...]] = ()  # kernels/ files the kernel file needs first
    kernel_defines: tuple[str, ...] = ()  # per-instance specialisation (see cl.context.program_for)
    schema: ClassVar[tuple[Param, ...]]             # the numeric parameters (all the fitter sees)
    choices: ClassVar[tuple[Param, ...]] = ()       # choice parameters (Param.choice)
    # per earlier model-file version, the choices whose default has changed since: what a
    # file of that version meant by leaving them out (kescl.models.model_from_dict)
    earlier_choice_defaults: ClassVar[dict[int, dict[str, str]]] = {}
    summary: ClassVar[str]
    example_file: ClassVar[str]                     # its example model file (kescl.presets.example_model)

    def __init__(self, params: dict | None = None, *, source: str = "model"):
        self.source = source
        self.params = self._validate(dict(params or {}))

    # --- parameters --------------------------------------------------------------

    @classmethod
    def parameters(cls) -> tuple[Param, ...]:
        """Every parameter of a model file: the numeric schema, then the choices."""
        return (*cls.schema, *cls.choices)

    def _validate(self, raw: dict) -> dict:
        known = {p.name for p in self.parameters()}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise KesclError(f"{self.source}: unknown parameter(s) {', '.join(unknown)} for model "
                             f"'{self.name}'; known: {', '.join(sorted(known))}.")
        out = {}
        for p in self.parameters():
            value = raw.get(p.name, p.default)
            out[p.name] = self._check_param(p, value)
        self._check_joint(out)
        return out

    def _check_param(self, p: Param, value):
        where = f"{self.source}: parameter '{p.name}' of model '{self.name}'"
        if p.choices:
            if value not in p.choices:
                raise KesclError(f"{where} must be one of {', '.join(repr(c) for c in p.choices)}, "
                                 f"got {value!r}.")
            return value
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise KesclError(f"{where} must be numeric, got {value!r}.") from None
        if p.size == 3 and arr.ndim == 0:
            arr = np.full(3, float(arr))  # an achromatic value for an RGB parameter
        if p.size in (1, 3):
            want = () if p.size == 1 else (3,)
            if arr.shape != want:
                raise KesclError(f"{where} must be {'a number' if p.size == 1 else 'a number or [r, g, b]'}, "
                                 f"got shape {list(arr.shape)}.")
        elif arr.ndim != 1 or arr.size < 2:
            raise KesclError(f"{where} must be a list of at least two numbers.")
        if not np.all(np.isfinite(arr)):
            raise KesclError(f"{where} contains NaN or Inf; every value must be finite.")
        if np.any(arr < p.lo) or np.any(arr > p.hi):
            raise KesclError(f"{where} must lie within [{p.lo:g}, {p.hi:g}], got {arr.tolist()}.")
        return float(arr) if p.size == 1 else arr

    def _check_joint(self, params: dict) -> None:
        """Constraints between parameters (override)."""

    @classmethod
    def checks_params_as_base(cls) -> bool:
        """Whether the class checks its parameters one by one as this base class does (it overrides
        none of __init__, _validate, _check_param), so :meth:`from_checked` builds what __init__ would."""
        return (cls.__init__ is Model.__init__ and cls._validate is Model._validate
                and cls._check_param is Model._check_param)

    @classmethod
    def from_checked(cls, params: dict, *, source: str = "model") -> "Model":
        """A model of parameters each already as :meth:`_check_param` returns it (every parameter
        present, in :meth:`parameters` order, numbers as floats and float64 arrays, within their
        bounds): only the joint constraints are checked. For the fit's parameter box, which decodes
        into the bounds (kescl.fit.space); everything a user gives goes through __init__."""
        model = cls.__new__(cls)
        model.source = source
        model.params = params
        model._check_joint(params)
        return model

    @classmethod
    def choice_defines(cls, params: dict) -> tuple[str, ...]:
        """Kernel switches fixed by the choices alone (a choice absent from ``params`` takes its
        default): a fit's general program may use them, since no fit changes a choice (override)."""
        return ()

    def with_params(self, **changes) -> "Model":
        merged = {**self.to_dict()["params"], **changes}
        return type(self)(merged, source=self.source)

    def to_dict(self) -> dict:
        """The model file's dict. A choice at its default is left out: the files and fits made
        before the choice existed read the same, and every listed parameter stays a number
        unless a choice was made."""
        def plain(v):
            return v.tolist() if isinstance(v, np.ndarray) else v
        defaults = {p.name: p.default for p in self.choices}
        return {"model": self.name, "params": {k: plain(v) for k, v in self.params.items()
                                               if k not in defaults or v != defaults[k]}}

    # --- evaluation --------------------------------------------------------------

    def pack(self) -> np.ndarray:
        """The float64 parameter vector the kernel reads (layout documented in the kernel file)."""
        raise NotImplementedError

    def reference(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """float64 BRDF (N, 3) in 1/sr at unit direction pairs (N, 3) in the fabric frame."""
        raise NotImplementedError

    @property
    def mirror_symmetric(self) -> bool:
        """True when f is unchanged by the reflection y -> -y (weft axis a mirror line).

        The anisotropic table writer computes half the phi_h bins when it holds.
        """
        return True

    # Capabilities the fitter reads (kescl.fit names no model; formats/losses.md):
    diffuse_param: ClassVar[str | None] = "diffuse"   # the Lambertian albedo rho_d, RGB
    fresnel_params: ClassVar[tuple[str, ...]] = ()    # only a spread of theta_d identifies them
    leaf_params: ClassVar[tuple[str, ...]] = ()       # vanish at the four measured orientations
    leaf_shape_param: ClassVar[str | None] = None     # of leaf_params, the exponent of |sin 4 psi|
    # (param, other, total): param <= total - other per channel, kept by reparametrising the box
    energy_budget: ClassVar[tuple[str, str, float] | None] = None
    # Seed mode (kescl.fit.seed) builds these curves from specular-plane samples, one per
    # orientation 0, 45, 90, 135 degrees, on theta_h nodes spaced by `curve_step_param`:
    seed_curves: ClassVar[tuple[str, ...]] = ()
    curve_step_param: ClassVar[str | None] = None
    curves_normalised: ClassVar[bool] = False         # a normalised distribution: only their shape matters
    seed_neutral: ClassVar[dict] = {}                 # values giving the form's specular-plane factor
    # Where a fit tries every value of the choices, one global stage (a basin search on a stride)
    # gives every value's local starts; it evaluates in these values (by default the first tried)
    shared_search_choices: ClassVar[dict[str, str]] = {}

    @classmethod
    def seed_factor_follows_curves(cls, params: dict) -> bool:
        """Whether the specular-plane factor depends on the curves themselves (masking from D)."""
        return False

    # Symmetries every woven-fabric model here has; table writers rely on them to
    # skip work, and a model that lacks one must override it.
    reciprocal: ClassVar[bool] = True            # f(wi, wo) = f(wo, wi)
    two_fold_symmetric: ClassVar[bool] = True    # unchanged by a half turn about the normal
    # True when f depends on the fabric's orientation only through the half vector's
    # azimuth phi_h (the rest on rotation-invariant angles): with mirror symmetry the
    # rotations psi and pi - psi then give every isotropic-table cell the same value, and
    # the table evaluates half of them (tabulate.grid_rotations).
    half_vector_anisotropy: ClassVar[bool] = False

    def lobe_azimuth_width(self) -> float | None:
        """The specular lobe's narrowest relative width in the fabric rotation phi_h
        (1 for an isotropic lobe), from which the isotropic table picks its rotation
        count (kescl.tabulate.rotations_for); None: no rule, the default count."""
        return None

    def rotation_kinks(self) -> str | None:
        """What puts kinks into the isotropic table's integrand as a function of the fabric
        rotation (a table read piecewise-linearly, a max or min), in a few words; None where it
        is smooth. The midpoint rule then converges only as O(h^2), which no lobe width
        describes, and kescl.tabulate.rotations_for measures the count instead."""
        return None

    def grid_rotation_values(self, az: np.ndarray) -> np.ndarray:
        """(len(az), k) float64: what the grid kernels' grid_terms reads per fabric rotation
        az (kernels/grid.h), computed once per table. By default cos and sin; a model whose
        rotation-dependent factors depend on the rotation alone puts them here."""
        return np.stack([np.cos(az), np.sin(az)], axis=1)

    @property
    def iso_mirror_symmetric(self) -> bool:
        """True when the rotation-averaged (isotropic) table is even in phi_d.

        Holds for mirror-symmetric fabrics, and also for any model whose
        anisotropy enters only through the half vector (the rest depending on
        cos theta_i, cos theta_o, cos theta_d symmetrically): averaging over
        phi_h then leaves a function of |cos phi_d|. Tabulation computes half
        the phi_d axis when it holds.
        """
        return self.mirror_symmetric


# --- shared reference helpers (float64 NumPy twins of kernels/common.h) ------------

def fresnel_dielectric(c: np.ndarray, eta: float) -> np.ndarray:
    """Unpolarised dielectric Fresnel reflectance at cos(angle) c for relative index eta."""
    g = np.sqrt(np.maximum(eta * eta - 1.0 + c * c, 0.0))
    a = (g - c) / (g + c)
    b = (c * (g + c) - 1.0) / (c * (g - c) + 1.0)
    return 0.5 * a * a * (1.0 + b * b)


def half_vector(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """normalize(wi + wo), safe when the sum is tiny (np.linalg.norm squares it and
    underflows below ~1e-154): scaled by its largest component first. wi = -wo
    (only possible across the horizon) gives the normal."""
    h = wi + wo
    big = np.max(np.abs(h), axis=-1, keepdims=True)
    h = np.where(big > 0, h / np.where(big > 0, big, 1.0), [0.0, 0.0, 1.0])
    return h / np.sqrt(np.sum(h * h, axis=-1, keepdims=True))


INV_PI = 1.0 / math.pi
