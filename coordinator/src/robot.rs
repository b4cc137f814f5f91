//! Building the initial lattice a configuration asks for.

use shared::config::RobotSpec;
use world::Lattice;

#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error(transparent)]
    Lattice(#[from] world::LatticeError),
    #[error("field `robot`: give `modules` or `lattice`")]
    Missing,
}

/// The initial lattice of `spec` (with `modules` instead of the spec's size when given:
/// IGAPS's stages).
pub fn initial_lattice(spec: &RobotSpec) -> Result<Lattice, RobotError> {
    match (&spec.modules, &spec.lattice) {
        (_, Some(text)) => {
            let name = spec.lattice_file.as_deref().unwrap_or("robot.lattice");
            Ok(world::parse_lattice(text, name)?)
        }
        (Some(n), None) => Ok(Lattice::rectangle(*n)),
        (None, None) => Err(RobotError::Missing),
    }
}
