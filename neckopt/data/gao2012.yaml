# The prototype of Gao, Xu, Zhao & Xi (2012), Advanced Robotics 26, Table 1 and section 3.4.
# SI units throughout; each key's unit is in its comment.
name: gao2012
gravity: 9.81                  # m/s^2 (the paper does not state g)
spring:
  free_length: 0.1016          # l0, m
  pitch: 0.0195                # h0, m
  shear_modulus: 81.2e9        # G, Pa
  youngs_modulus: 196.5e9      # E, Pa
  coil_radius: 0.02273         # r, m (mean coil radius)
  wire_diameter: 0.00376       # d, m
  rate: 4153                   # K, N/m
  # flexural_rigidity: 0.2321  # beta0, N*m^2; optional override (the paper prints 0.2321,
  #                            # its own formula on this table gives 0.2382)
geometry:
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
design:
  base_radius_bounds: [0.03, 0.08]      # m
  platform_radius_bounds: [0.03, 0.08]  # m
elastica:
  nodes: 16                    # polynomial degree of the Chebyshev collocation of eq. (18)
