# The six-cable neck of configs/hex60.yaml (cables 60 degrees apart, cable 1 on +y) set up for
# co-design like configs/gao2012_codesign.yaml: the anchors and the spring's wire, coil radius,
# active coils and free length chosen together under the same limits, the height t0 = 85 mm kept.
# Everything else is configs/gao2012_codesign.yaml's. `neckopt design` co-designs it (issue 14):
# the linear spine under min-norm (the default), or `--model elastica` under planar.
# SI units throughout; each key's unit is in its comment.
name: hex60_codesign
gravity: 9.81                  # m/s^2 (the paper does not state g)
spring:
  free_length: 0.1016          # l0, m
  pitch: 0.0195                # h0, m
  shear_modulus: 81.2e9        # G, Pa
  youngs_modulus: 196.5e9      # E, Pa
  coil_radius: 0.02273         # r, m (mean coil radius)
  wire_diameter: 0.00376       # d, m
  rate: 4153                   # K, N/m (the co-designed spring's follows G d^4 / (8 D^3 n))
  # Allowed Wahl-corrected wire shear stress, Pa: music wire (ASTM A228) of 2-4 mm has
  # S_ut = 2211 MPa mm^0.145 / d^0.145 = 1.8-1.9 GPa (Shigley, Table 10-4); 500 MPa is ~0.27 S_ut,
  # below the 45 % static allowable, kept low for the neck's load cycles.
  max_shear_stress: 500.0e6
  # flexural_rigidity: 0.2321  # beta0, N*m^2; optional override (the paper prints 0.2321,
  #                            # its own formula on this table gives 0.2382)
geometry:
  cable_angles_deg: [90, 150, 210, 270, 330, 30]   # alpha_i of the base anchors A_i, degrees from +x
  base_radius: 0.06            # a, m
  platform_radius: 0.05        # b, m
payload:
  mass: 0.05                   # m, kg (scalar, or [min, max] for a payload set)
  com_height: 0.0              # h, m above o along the platform z axis (scalar or [min, max])
pose:
  t0: 0.085                    # height of the platform origin o, m
workspace:
  theta_p_max_deg: 20          # largest bend, degrees
limits:
  tension_min: 0.0             # N
  tension_max: null            # N; null = no upper limit
  clearance: 0.001             # m: least gap between a cable and the coils' outer surface
  buckling_margin: 2.0         # least F2_cr / F2 (Euler load of the compressed spring over F2)
design:
  base_radius_bounds: [0.03, 0.08]      # m
  platform_radius_bounds: [0.03, 0.08]  # m
  wire_diameter_bounds: [0.002, 0.006]  # m
  coil_radius_bounds: [0.010, 0.030]    # m (mean coil radius)
  active_coils_bounds: [3, 15]
  free_length_bounds: [0.086, 0.200]    # m
  spring_index_bounds: [4, 16]          # D / d
  # The least preload F2 = K (l0 - t0), N: the prototype's 68.9 N, so the head is held up as
  # firmly (without it the softest, least compressed spring always wins: tensions need stiffness
  # to push against, and nothing else in the model asks for it).
  min_compression: 68.9
elastica:
  nodes: 16                    # polynomial degree of the Chebyshev collocation of eq. (18)
