//! Checks across every consumer of the GPU runtime (the network, the planner, the robot
//! loop), kept here at the crate's root so the runtime itself imports none of them.

use crate::gpu::kernel::testing::{layouts_match, storage_buffers};
use crate::gpu::kernel::KernelKey;

fn every_kernel() -> Vec<KernelKey> {
    let mut v = crate::gpu::net_kernels::all();
    v.extend(crate::planner::gpu_kernels::MPPI);
    v.extend(crate::gpu_loop::kernels::ROBOT_LOOP);
    v
}

/// Every struct a shader binds as uniform or storage (directly or as an array's element)
/// must have a host mirror with the same member names, offsets and sizes, and the same
/// size: the one check that the two copies of each layout have not drifted.
#[test]
fn every_bound_wgsl_struct_matches_its_host_struct() {
    let host = crate::gpu::kernels::host_layouts()
        .into_iter()
        .chain(crate::planner::gpu::host_layouts())
        .chain(crate::gpu_loop::kernels::host_layouts())
        .collect();
    layouts_match(&every_kernel(), host);
}

/// Storage buffers each kernel binds (counted in the module): none needs more than
/// `tiling::STORAGE_BUFFERS_NEEDED` (6), which the adapter check requires — within the 8
/// per stage of WebGPU's defaults and a Raspberry Pi 5, above OpenGL ES 3.1's 4.
#[test]
fn storage_buffers_per_kernel_fit_the_adapter_check() {
    let mut counts: Vec<String> = Vec::new();
    let mut most = 0;
    for key in every_kernel() {
        let n = storage_buffers(key);
        counts.push(format!("{}: {n}", key.entry()));
        most = most.max(n);
    }
    counts.dedup();
    eprintln!("storage buffers per kernel: {}", counts.join(", "));
    assert_eq!(
        most,
        crate::gpu::tiling::STORAGE_BUFFERS_NEEDED,
        "{counts:?}"
    );
}

/// Every shader file in `shaders/` is owned (and so validated) by one consumer.
#[test]
fn shader_files_in_the_tree_are_all_covered() {
    let owned: Vec<&str> = crate::gpu::net_kernels::FILES
        .iter()
        .chain(&crate::planner::gpu_kernels::FILES)
        .chain(&crate::gpu_loop::kernels::FILES)
        .copied()
        .collect();
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/shaders");
    for e in std::fs::read_dir(dir).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        if name.ends_with(".wgsl") {
            assert!(
                owned.contains(&name.as_str()),
                "{name} is not validated by any owner"
            );
        }
    }
    let mut sorted = owned.clone();
    sorted.sort();
    sorted.dedup();
    assert_eq!(sorted.len(), owned.len(), "a shader file has two owners");
}
