//! The lattice text format: `#` module, `X` obstacle, `.` empty; the last line is y = 0 and
//! the first character of a line is x = 0; blank lines are ignored.

use crate::lattice::{Lattice, Pos};

/// A lattice file that cannot be used; line and column are 1-based, as an editor shows them.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum LatticeError {
    #[error("{source_name}:{line}:{column}: unexpected character {found:?} (expected '#' module, 'X' obstacle or '.' empty)")]
    BadChar {
        source_name: String,
        line: usize,
        column: usize,
        found: char,
    },
    #[error("{source_name}: no modules (a lattice needs at least one '#')")]
    NoModules { source_name: String },
    #[error("{source_name}: the robot is not face-connected: {components} separate pieces (e.g. the module at line {line}, column {column} is not connected to the module at line {other_line}, column {other_column})")]
    Disconnected {
        source_name: String,
        components: usize,
        line: usize,
        column: usize,
        other_line: usize,
        other_column: usize,
    },
    #[error("{source_name}: {count} modules is more than this build accepts ({max})")]
    TooLarge {
        source_name: String,
        count: usize,
        max: usize,
    },
}

/// Most modules a lattice file may hold.
pub const MAX_MODULES: usize = 1_000_000;

/// Parses `text`; `source_name` (a file name) goes into errors. Module ids are given in
/// order of x, then y. A robot that is not face-connected is refused.
pub fn parse_lattice(text: &str, source_name: &str) -> Result<Lattice, LatticeError> {
    let lines: Vec<(usize, &str)> = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.strip_suffix('\r').unwrap_or(l)))
        .filter(|(_, l)| !l.trim().is_empty())
        .collect();
    let top = lines.len() as i32 - 1;
    let mut modules = Vec::new();
    let mut obstacles = Vec::new();
    // Where each module came from, for error messages.
    let mut origin = std::collections::HashMap::new();
    for (row, (line_no, line)) in lines.iter().enumerate() {
        let y = top - row as i32;
        for (col, ch) in line.chars().enumerate() {
            let p = Pos::new(col as i32, y);
            match ch {
                '#' => {
                    modules.push(p);
                    origin.insert(p, (*line_no, col + 1));
                }
                'X' => obstacles.push(p),
                '.' => {}
                other => {
                    return Err(LatticeError::BadChar {
                        source_name: source_name.to_string(),
                        line: *line_no,
                        column: col + 1,
                        found: other,
                    })
                }
            }
        }
    }
    if modules.is_empty() {
        return Err(LatticeError::NoModules {
            source_name: source_name.to_string(),
        });
    }
    if modules.len() > MAX_MODULES {
        return Err(LatticeError::TooLarge {
            source_name: source_name.to_string(),
            count: modules.len(),
            max: MAX_MODULES,
        });
    }
    modules.sort();
    let lattice = Lattice::new(modules, obstacles);
    let pieces = crate::connectivity::components(&lattice);
    if pieces > 1 {
        let (a, b) = two_unconnected(&lattice);
        let (line, column) = origin[&a];
        let (other_line, other_column) = origin[&b];
        return Err(LatticeError::Disconnected {
            source_name: source_name.to_string(),
            components: pieces,
            line,
            column,
            other_line,
            other_column,
        });
    }
    Ok(lattice)
}

/// Two modules in different pieces (the first module and one it cannot reach).
fn two_unconnected(l: &Lattice) -> (Pos, Pos) {
    let n = l.module_count();
    let mut seen = vec![false; n];
    let mut stack = vec![0u32];
    seen[0] = true;
    while let Some(id) = stack.pop() {
        let p = l.position(id);
        for d in [
            shared::Dir::N,
            shared::Dir::E,
            shared::Dir::S,
            shared::Dir::W,
        ] {
            if let crate::Cell::Module(m) = l.cell(p.step(d)) {
                if !seen[m as usize] {
                    seen[m as usize] = true;
                    stack.push(m);
                }
            }
        }
    }
    let other = seen.iter().position(|s| !s).unwrap_or(0);
    (l.position(0), l.position(other as u32))
}

/// The lattice in the text format, over the bounding box of modules and obstacles.
pub fn to_text(l: &Lattice) -> String {
    let (lo, hi) = l.bounding_box();
    let mut s = String::new();
    for y in (lo.y..=hi.y).rev() {
        for x in lo.x..=hi.x {
            s.push(match l.cell(Pos::new(x, y)) {
                crate::Cell::Empty => '.',
                crate::Cell::Obstacle => 'X',
                crate::Cell::Module(_) => '#',
            });
        }
        s.push('\n');
    }
    s
}

/// Reads and parses a lattice file.
pub fn read_lattice(path: &std::path::Path) -> Result<Lattice, ReadLatticeError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReadLatticeError::Io {
        path: path.display().to_string(),
        source,
    })?;
    Ok(parse_lattice(&text, &path.display().to_string())?)
}

#[derive(Debug, thiserror::Error)]
pub enum ReadLatticeError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error(transparent)]
    Lattice(#[from] LatticeError),
}

/// A configuration's robot that cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error(transparent)]
    Lattice(#[from] LatticeError),
    #[error("field `robot`: give `modules` or `lattice`")]
    Missing,
}

/// The initial lattice of a run's robot: its lattice text, or a compact rectangle.
pub fn initial_lattice(spec: &shared::config::RobotSpec) -> Result<Lattice, RobotError> {
    match (&spec.modules, &spec.lattice) {
        (_, Some(text)) => {
            let name = spec.lattice_file.as_deref().unwrap_or("robot.lattice");
            Ok(parse_lattice(text, name)?)
        }
        (Some(n), None) => Ok(Lattice::rectangle(*n)),
        (None, None) => Err(RobotError::Missing),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coordinates_and_ids() {
        let l = parse_lattice("\n#..\n\n##X\n", "t").expect("parses");
        assert_eq!(
            l.positions(),
            &[Pos::new(0, 0), Pos::new(0, 1), Pos::new(1, 0)]
        );
        assert_eq!(l.obstacles(), &[Pos::new(2, 0)]);
        assert_eq!(to_text(&l), "#..\n##X\n");
    }

    #[test]
    fn bad_character_names_line_and_column() {
        let e = parse_lattice("###\n#a#\n", "robot.txt").unwrap_err();
        assert_eq!(
            e,
            LatticeError::BadChar {
                source_name: "robot.txt".into(),
                line: 2,
                column: 2,
                found: 'a'
            }
        );
        assert!(e.to_string().starts_with("robot.txt:2:2:"));
    }

    #[test]
    fn empty_and_disconnected_are_refused() {
        assert!(matches!(
            parse_lattice("", "e"),
            Err(LatticeError::NoModules { .. })
        ));
        assert!(matches!(
            parse_lattice("..X\n", "e"),
            Err(LatticeError::NoModules { .. })
        ));
        let e = parse_lattice("#.#\n", "d").unwrap_err();
        assert!(
            matches!(e, LatticeError::Disconnected { components: 2, .. }),
            "{e}"
        );
        // Diagonal contact does not connect.
        assert!(parse_lattice("#.\n.#\n", "d").is_err());
        // Obstacles do not connect.
        assert!(parse_lattice("#X#\n", "d").is_err());
    }

    #[test]
    fn crlf_is_accepted() {
        assert_eq!(
            parse_lattice("##\r\n##\r\n", "w")
                .expect("parses")
                .module_count(),
            4
        );
    }
}
