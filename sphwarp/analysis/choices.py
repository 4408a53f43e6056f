"""The dispersion relation's options (:mod:`sphwarp.analysis.dispersion`), pure Python: the
command line offers them without importing NumPy."""

HESSIANS = ("directional", "laplacian")
R_MODELS = ("constant", "perturbed")
BRANCHES = ("longitudinal", "transverse")
EOS_KINDS = ("tait", "linear")
