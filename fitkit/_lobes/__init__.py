"""One lobe per file; this module collects them."""

from ._base import AbstractLobe as AbstractLobe, QuadratureHint as QuadratureHint
from ._abstract_polynomial import AbstractPolynomialLobe as AbstractPolynomialLobe
from .beckmann import Beckmann as Beckmann
from .blinn_phong import BlinnPhong as BlinnPhong
from .cos_cubic import CosCubic as CosCubic
from .cos_quadratic import CosQuadratic as CosQuadratic
from .fresnel import SchlickFresnel as SchlickFresnel
from .ggx import GGX as GGX
from .lambert import Lambert as Lambert
from .lyon import Lyon as Lyon
from .phong import Phong as Phong
from .poly_lobe import PolyLobe as PolyLobe
from .poly_ndf import PolyNDF as PolyNDF
from .scaled import Scaled as Scaled
from .schlick import Schlick as Schlick
