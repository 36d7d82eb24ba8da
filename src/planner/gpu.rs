//! GPU planner (placeholder while the CPU path lands).
use super::*;
/// The WGSL planner.
pub struct GpuPlanner;
impl GpuPlanner {
    /// Not yet.
    pub fn new(
        _c: std::sync::Arc<crate::gpu::GpuContext>,
        _cfg: PlannerConfig,
        _m: &CostMap,
    ) -> Result<Self> {
        Err(Error::Planner("gpu planner not yet".into()))
    }
}
impl Planner for GpuPlanner {
    fn plan(&mut self, _s: State, _g: [f32; 2]) -> Result<Plan> {
        unreachable!()
    }
    fn set_costmap(&mut self, _m: &CostMap) -> Result<()> {
        Ok(())
    }
    fn reset(&mut self) {}
    fn config(&self) -> &PlannerConfig {
        unreachable!()
    }
    fn backend(&self) -> String {
        String::new()
    }
}
