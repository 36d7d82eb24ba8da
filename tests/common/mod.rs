//! Helpers shared by the integration tests.
#![allow(dead_code)]

use rsnet::gpu::GpuContext;
use std::sync::Arc;

/// The GPU context for GPU tests. Without an adapter the test is skipped (returns `None`)
/// unless `RSNET_REQUIRE_GPU=1` (as CI sets), where it fails.
pub fn gpu() -> Option<Arc<GpuContext>> {
    match GpuContext::shared() {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            if std::env::var("RSNET_REQUIRE_GPU")
                .map(|v| v == "1")
                .unwrap_or(false)
            {
                panic!("RSNET_REQUIRE_GPU=1 but no GPU is usable: {e}");
            }
            eprintln!("skipping GPU test: {e}");
            None
        }
    }
}
