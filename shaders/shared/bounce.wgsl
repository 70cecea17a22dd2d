// Bounce-back of one link (twin of lbm-core's `Link::value` in
// cpu/boundaries.rs and the reference's `pull`): half-way with Ladd's
// moving-wall term, or Bouzidi, Firdaouss and Lallemand's linear
// interpolation when the fluid cell has a row of wall distances
// (common.wgsl's wall table). Put in front of the stages that pull
// populations: stream_collide, refine_spatial, boundaries.

// The population q of fluid cell c at p bounced back from wall slot `slot`
// (`pull_source` gave it): with i = OPP[q] and add Ladd's term,
//   half-way          f*_i(c) + add
//   d < 1/2           2 d f*_i(c) + (1 - 2 d) f*_i(c + e_q) + add
//                     (f*_i(c) + add without a fluid cell c + e_q, wrapped
//                     across periodic faces)
//   d >= 1/2          (f*_i(c) + (2 d - 1) f*_q(c) + add) / (2 d)
fn bounce_back(q: u32, c: u32, p: vec3<u32>, slot: u32) -> f32 {
    let own = src_load(OPP[q], c);
    let row = cells[c] >> 8u;
    var d = -1.0;
    if (row != 0u) {
        d = walls[params.link_base + (row - 1u) * Q + q];
    }
    // Ladd's term where the link meets the wall: c - d e_q (half-way: d = 1/2).
    let add = wall_add_at(slot, q, vec3<f32>(p) - select(0.5, d, d >= 0.0) * vec3<f32>(E[q]));
    if (d < 0.0) {
        return own + add;
    }
    if (d < 0.5) {
        // The cell beyond, c + e_q, wrapped across periodic faces.
        var b = vec3<i32>(p) + E[q];
        let n = vec3<i32>(i32(params.nx), i32(params.ny), i32(params.nz));
        var inside = true;
        for (var a = 0u; a < 3u; a++) {
            if (b[a] < 0 || b[a] >= n[a]) {
                let face = 2u * a + select(0u, 1u, b[a] >= n[a]);
                inside = inside && params.faces[face].kind == BC_PERIODIC;
                b[a] = (b[a] + n[a]) % n[a];
            }
        }
        if (inside) {
            let bc = cell_at(vec3<u32>(b));
            if (!is_solid(cell_kind(bc))) {
                return 2.0 * d * own + (1.0 - 2.0 * d) * src_load(OPP[q], bc) + add;
            }
        }
        return own + add;
    }
    return (own + (2.0 * d - 1.0) * src_load(q, c) + add) / (2.0 * d);
}
