# Tail description (docs/formats.md) of the paper's 20 cm, 0.5 mm steel tail in silicone oil,
# the nominal scene of the virtual rig and of the model node.
length_m: 0.20
stiffness_n_m2: 6.1e-4
xi_perp_pa_s: 6.82
xi_par_pa_s: 3.47
