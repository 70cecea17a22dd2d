// Density and velocity from the stored post-collision populations (twin of
// lbm-core's cpu/macroscopic.rs). With Guo forcing the post-collision first
// moment is rho u + F/2, so u = (sum f* e - F/2) / rho. Solid cells report
// rho = 1 and their wall velocity.
//
// Bindings: group 0 grid, group 1 `src` (read), group 2 `out` (4 planes:
// rho, ux, uy, uz; read_write).

const WG_MACRO: u32 = 64u;

@compute @workgroup_size(64)
fn macroscopic(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let c = launch_index(wid, nwg, lid, WG_MACRO);
    if (c >= params.cells) {
        return;
    }
    let info = cells[c];
    var rho = 1.0;
    var u: vec3<f32>;
    if (is_solid(info & 0xffu)) {
        u = slot_velocity_at(FACE_SLOTS + (info >> 16u), vec3<f32>(cell_coords(c)));
    } else {
        // Shifted populations: their sum is rho - 1.
        var rd = 0.0;
        var j = vec3<f32>(0.0);
        // @unroll
        for (var q = 0u; q < Q; q++) {
            let v = src_load(q, c);
            rd += v;
            j = accumulate(j, E[q], v);
        }
        rho = 1.0 + rd;
        u = (j - 0.5 * spec_force_at(c)) / rho;
    }
    out_store(0u, c, rho);
    out_store(1u, c, u.x);
    out_store(2u, c, u.y);
    out_store(3u, c, u.z);
}
