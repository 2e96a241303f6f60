"""What the GBuffer, the reference and the tracer share of the BSDFs: which lobes count as
glossy (`lobes`) and the GGX directional-albedo table (`brdf_table`, its committed data)."""
