//! Topology report (being written).
use super::Mesh;
#[derive(Clone, Debug, PartialEq)]
pub struct TopologyReport {}
pub fn topology(_mesh: &Mesh) -> TopologyReport { TopologyReport {} }
