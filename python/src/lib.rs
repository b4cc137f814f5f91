//! `srmr._core`: the world crate's episode core ([`world::episode::EpisodeCore`], the one
//! the engine and the world-server play) for Python. No rule lives here: a move's
//! legality, the observations, the turn order and the reward are the world's.
//!
//! - [`World`]: one robot, stepped one module turn at a time in the world's turn order
//!   (the AEC environment) or one round at a time with every module's action given at the
//!   round's start (the parallel environment); or, in asynchronous execution, one action
//!   at a time in the order of the modules' clocks ([`Clocks`], the engine's simulated
//!   clocks). A world copies exactly (`__deepcopy__`: a clone) and pickles (`__reduce__`:
//!   its options, the stream at the episode's start and the actions since, replayed).
//! - [`Batch`]: many worlds stepped together from numpy arrays (one Python call per turn
//!   or per round of all of them).
//!
//! The Python layer (`python/srmr/`) turns these into PettingZoo environments.

use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyIndexError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use shared::observation::{decode, Seen};
use shared::rng::{self, Pcg64Mcg};
use shared::{ActionSet, ObservationModel};
use world::episode::{Rules, Turn};
use world::{Lattice, Pos};

mod env;
use env::{Clocks, Env, Execution};

fn value_error(m: impl Into<String>) -> PyErr {
    PyValueError::new_err(m.into())
}

fn action_set_name(a: ActionSet) -> &'static str {
    match a {
        ActionSet::Standard => "standard",
        ActionSet::Async11 => "async11",
    }
}

fn parse_rules(observation: &str, actions: &str, steps: u32) -> PyResult<Rules> {
    let observation = ObservationModel::parse(observation).ok_or_else(|| {
        value_error(format!(
            "observation {observation:?}: expected moore2, moore3 or vonneumann"
        ))
    })?;
    let actions = match actions.to_ascii_lowercase().as_str() {
        "standard" => ActionSet::Standard,
        "async11" => ActionSet::Async11,
        other => {
            return Err(value_error(format!(
                "actions {other:?}: expected standard or async11"
            )))
        }
    };
    if steps == 0 || steps > 100_000 {
        return Err(value_error(format!("steps {steps} is not in 1..=100000")));
    }
    Ok(Rules {
        observation,
        actions,
        steps,
    })
}

/// The robot: `modules` as a compact rectangle (`world::Lattice::rectangle`) or `lattice`
/// text (`#` module, `X` obstacle, `.` empty, last line y = 0; `source` names it in
/// errors), plus `obstacles` cells.
fn build_lattice(
    modules: Option<u32>,
    lattice: Option<&str>,
    source: &str,
    obstacles: &[(i32, i32)],
) -> PyResult<Lattice> {
    let base = match (modules, lattice) {
        (Some(_), Some(_)) => return Err(value_error("give modules or lattice, not both")),
        (None, None) => return Err(value_error("give modules or lattice")),
        (Some(n), None) => {
            if n == 0 || n as usize > world::format::MAX_MODULES {
                return Err(value_error(format!(
                    "modules {n} is not in 1..={}",
                    world::format::MAX_MODULES
                )));
            }
            Lattice::rectangle(n)
        }
        (None, Some(text)) => {
            world::parse_lattice(text, source).map_err(|e| value_error(e.to_string()))?
        }
    };
    if obstacles.is_empty() {
        return Ok(base);
    }
    let mut all: Vec<Pos> = base.obstacles().to_vec();
    for &(x, y) in obstacles {
        let p = Pos::new(x, y);
        if base.is_module(p) {
            return Err(value_error(format!(
                "obstacle ({x}, {y}) is on a module of the robot"
            )));
        }
        if !all.contains(&p) {
            all.push(p);
        }
    }
    Ok(Lattice::new(base.positions().to_vec(), all))
}

/// The options of a world, as the constructors take them.
struct Options<'a> {
    modules: Option<u32>,
    lattice: Option<&'a str>,
    source: &'a str,
    obstacles: Vec<(i32, i32)>,
    observation: &'a str,
    actions: &'a str,
    steps: u32,
    seed: u64,
    execution: &'a str,
    period: f64,
    observation_delay: f64,
}

/// The execution named `execution` with these clocks.
fn parse_execution(execution: &str, period: f64, delay: f64) -> PyResult<Execution> {
    match execution.to_ascii_lowercase().as_str() {
        "sync" => Ok(Execution::Sync),
        "async" => {
            if !(period.is_finite() && period > 0.0) {
                return Err(value_error(format!(
                    "period {period}: the clocks' mean period must be a positive number"
                )));
            }
            if !(delay.is_finite() && delay >= 0.0) {
                return Err(value_error(format!(
                    "observation_delay {delay}: must be a number >= 0"
                )));
            }
            Ok(Execution::Async(Box::new(Clocks::new(period, delay))))
        }
        other => Err(value_error(format!(
            "execution {other:?}: expected sync or async"
        ))),
    }
}

fn env_from(o: Options) -> PyResult<Env> {
    let rules = parse_rules(o.observation, o.actions, o.steps)?;
    let initial = build_lattice(o.modules, o.lattice, o.source, &o.obstacles)?;
    let exec = parse_execution(o.execution, o.period, o.observation_delay)?;
    Ok(Env::new(rules, initial, o.seed, exec))
}

/// What a pickled world holds (see `World.__reduce__`), in a tuple of plain values:
/// the format's version, the rules, the seed, the robot (module cells by id, obstacles),
/// the execution and its clocks, the world's stream now, and, once an episode has begun,
/// the stream at its start and the actions taken since.
const STATE_VERSION: u32 = 1;

type WorldState = (
    u32,
    String,
    String,
    u32,
    u64,
    Vec<(i32, i32)>,
    Vec<(i32, i32)>,
    (String, f64, f64),
    Vec<u8>,
    Option<Vec<u8>>,
    Vec<u8>,
);

fn load_rng(bytes: &[u8], what: &str) -> PyResult<Pcg64Mcg> {
    rng::load_state(bytes)
        .ok_or_else(|| value_error(format!("world state: {what} does not decode")))
}

fn world_from_state(s: WorldState) -> PyResult<World> {
    let (version, observation, actions, steps, seed, modules, obstacles, clocks, now, begin, log) =
        s;
    let (execution, period, delay) = clocks;
    if version != STATE_VERSION {
        return Err(value_error(format!(
            "world state of version {version}: this build reads version {STATE_VERSION}"
        )));
    }
    let rules = parse_rules(&observation, &actions, steps)?;
    if modules.is_empty() || modules.len() > world::format::MAX_MODULES {
        return Err(value_error(format!(
            "world state: {} modules is not in 1..={}",
            modules.len(),
            world::format::MAX_MODULES
        )));
    }
    let mut cells = std::collections::HashSet::new();
    for &c in modules.iter().chain(&obstacles) {
        if !cells.insert(c) {
            return Err(value_error(format!(
                "world state: two things on cell ({}, {})",
                c.0, c.1
            )));
        }
    }
    let pos = |v: &[(i32, i32)]| v.iter().map(|&(x, y)| Pos::new(x, y)).collect::<Vec<_>>();
    let initial = Lattice::new(pos(&modules), pos(&obstacles));
    let exec = parse_execution(&execution, period, delay)?;
    let mut env = Env::new(rules, initial, seed, exec);
    let now = load_rng(&now, "the stream")?;
    let begin = begin
        .map(|b| load_rng(&b, "the episode's stream"))
        .transpose()?;
    env.restore(now, begin, &log)?;
    Ok(World { env, seed })
}

/// A world from the state `World.__reduce__` saved (how pickle restores one).
#[pyfunction]
fn _world_from_state(state: WorldState) -> PyResult<World> {
    world_from_state(state)
}

/// A numpy vector.
type Arr1<'py, T> = Bound<'py, PyArray1<T>>;

/// The lattice as an RGB picture (height x width x 3), the frame `coordinator render`
/// draws in its animations: the robot now, the start's centre of mass dashed.
fn picture<'py>(py: Python<'py>, env: &Env, title: &str) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let tr = world::draw::Trajectory {
        frames: vec![
            env.core.initial().positions().to_vec(),
            env.core.lattice().positions().to_vec(),
        ],
        obstacles: env.core.lattice().obstacles().to_vec(),
        title: title.to_string(),
    };
    let view = world::draw::view(&tr);
    let size = world::draw::frame_size(view).map_err(|e| value_error(e.to_string()))?;
    let mut buf = vec![0u8; size.w as usize * size.h as usize * 3];
    // Rounds done: the round under way's index, or every round begun at the episode's end.
    let done = match env.turn {
        Some(Turn::Act { step, .. }) => step,
        _ => env.core.rounds(),
    };
    let label = world::draw::frame_label(title, done as usize, tr.displacement(1));
    world::draw::render_frame(&tr, 1, view, size, &label, &mut buf)
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    PyArray1::from_vec(py, buf).reshape([size.h as usize, size.w as usize, 3])
}

/// One robot's world (see the module's documentation).
#[pyclass(module = "srmr._core")]
#[derive(Clone)]
struct World {
    env: Env,
    /// The seed it was made with.
    seed: u64,
}

#[pymethods]
impl World {
    #[new]
    #[pyo3(signature = (*, modules=None, lattice=None, source="lattice", obstacles=Vec::new(), observation="moore2", actions="standard", steps=50, seed=1, execution="sync", period=1.0, observation_delay=0.5))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        modules: Option<u32>,
        lattice: Option<&str>,
        source: &str,
        obstacles: Vec<(i32, i32)>,
        observation: &str,
        actions: &str,
        steps: u32,
        seed: u64,
        execution: &str,
        period: f64,
        observation_delay: f64,
    ) -> PyResult<World> {
        Ok(World {
            seed,
            env: env_from(Options {
                modules,
                lattice,
                source,
                obstacles,
                observation,
                actions,
                steps,
                seed,
                execution,
                period,
                observation_delay,
            })?,
        })
    }

    /// `sync` or `async`.
    #[getter]
    fn execution(&self) -> &'static str {
        match self.env.exec {
            Execution::Sync => "sync",
            Execution::Async(_) => "async",
        }
    }

    /// Asynchronous: the time of the action under way (0 in synchronous execution).
    #[getter]
    fn time(&self) -> f64 {
        match &self.env.exec {
            Execution::Sync => 0.0,
            Execution::Async(c) => c.now,
        }
    }

    /// What module `id` acts on: synchronous, what it sees now (just before its turn);
    /// asynchronous, what it saw at its last clock tick (the start's lattice before its
    /// first), which other modules' actions since may have made stale.
    fn view(&self, id: u32) -> PyResult<u32> {
        self.check_id(id)?;
        Ok(self.env.view(id))
    }

    /// An exact copy: the lattice, the stream, the episode under way.
    fn __copy__(&self) -> World {
        self.clone()
    }

    fn __deepcopy__(&self, _memo: &Bound<'_, PyDict>) -> World {
        self.clone()
    }

    /// Pickling: `_world_from_state` of the world's options, its stream and the episode
    /// under way (its start's stream and the actions taken since, replayed on loading).
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (WorldState,))> {
        let f = py.import("srmr._core")?.getattr("_world_from_state")?;
        let core = &self.env.core;
        let cells = |v: &[Pos]| v.iter().map(|p| (p.x, p.y)).collect::<Vec<_>>();
        let (execution, period, delay) = match &self.env.exec {
            Execution::Sync => ("sync", 1.0, 0.5),
            Execution::Async(c) => ("async", c.period, c.delay),
        };
        let state: WorldState = (
            STATE_VERSION,
            core.rules().observation.name().to_string(),
            action_set_name(core.rules().actions).to_string(),
            core.rules().steps,
            self.seed,
            cells(core.initial().positions()),
            cells(core.initial().obstacles()),
            (execution.to_string(), period, delay),
            rng::save_state(core.rng()),
            self.env.begin_rng.as_ref().map(rng::save_state),
            self.env.log.clone(),
        );
        Ok((f, (state,)))
    }

    /// Modules of the robot.
    #[getter]
    fn modules(&self) -> u32 {
        self.env.n()
    }

    /// Rounds of an episode.
    #[getter]
    fn steps(&self) -> u32 {
        self.env.core.rules().steps
    }

    /// Distinct observations (256, 6561 or 16).
    #[getter]
    fn observation_count(&self) -> usize {
        self.env.core.rules().observation.count()
    }

    #[getter]
    fn observation(&self) -> &'static str {
        self.env.core.rules().observation.name()
    }

    /// Actions of the action set (9 or 11).
    #[getter]
    fn action_count(&self) -> usize {
        self.env.core.rules().actions.count()
    }

    #[getter]
    fn actions(&self) -> &'static str {
        action_set_name(self.env.core.rules().actions)
    }

    /// Whether the lattice has obstacles.
    #[getter]
    fn has_obstacles(&self) -> bool {
        !self.env.core.initial().obstacles().is_empty()
    }

    /// Starts an episode from the initial robot; with `seed`, the world's stream (the turn
    /// order) starts anew from it, else it goes on from the last episode.
    #[pyo3(signature = (seed=None))]
    fn reset(&mut self, seed: Option<u64>) {
        self.env.reset(seed);
    }

    /// `(module, round)` of the turn under way, or None at the episode's end.
    fn current(&self) -> PyResult<Option<(u32, u32)>> {
        self.env.current()
    }

    /// Rounds begun in this episode.
    #[getter]
    fn rounds(&self) -> u32 {
        self.env.core.rounds()
    }

    /// What module `id` sees now (an observation index).
    fn observe(&self, id: u32) -> PyResult<u32> {
        self.check_id(id)?;
        Ok(self.env.core.observe(id))
    }

    /// What every module sees now, by id.
    fn observations<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u32>> {
        PyArray1::from_vec(py, self.env.observations())
    }

    /// The module whose turn it is takes action `a`: `(module, moved, dx)`, dx its move
    /// along x; the turn passes to the next module in the world's order.
    fn act(&mut self, a: i64) -> PyResult<(u32, bool, i32)> {
        let a = self.env.check_action(a)?;
        self.env.act(a)
    }

    /// One round: every module takes `actions[id]` (int64 array, by module id) at its turn
    /// in the world's order. `(moved, dx)` arrays by module id.
    fn step_round<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<(Arr1<'py, bool>, Arr1<'py, i32>)> {
        let n = self.env.n() as usize;
        let mut moved = vec![false; n];
        let mut dx = vec![0i32; n];
        self.env.round(actions.as_slice()?, &mut moved, &mut dx)?;
        Ok((PyArray1::from_vec(py, moved), PyArray1::from_vec(py, dx)))
    }

    /// The sum of the modules' x now minus at the episode's start (the reward times n).
    #[getter]
    fn sum_x_delta(&self) -> i64 {
        self.env.sum_x_delta()
    }

    /// The episode's reward so far: the centre of mass's eastward displacement, computed
    /// as the engine computes it (`world::episode::reward`).
    #[getter]
    fn episode_reward(&self) -> f64 {
        self.env.core.reward()
    }

    /// Module positions by id, as an (n, 2) int32 array of (x, y).
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i32>>> {
        let flat: Vec<i32> = self
            .env
            .core
            .lattice()
            .positions()
            .iter()
            .flat_map(|p| [p.x, p.y])
            .collect();
        PyArray1::from_vec(py, flat).reshape([self.env.n() as usize, 2])
    }

    /// The obstacles, as a list of (x, y).
    fn obstacles(&self) -> Vec<(i32, i32)> {
        self.env
            .core
            .lattice()
            .obstacles()
            .iter()
            .map(|p| (p.x, p.y))
            .collect()
    }

    /// The lattice now in the project's text format.
    fn to_text(&self) -> String {
        world::format::to_text(self.env.core.lattice())
    }

    /// The lattice now as an RGB array (height x width x 3, uint8).
    #[pyo3(signature = (title="srmr"))]
    fn render_rgb<'py>(&self, py: Python<'py>, title: &str) -> PyResult<Bound<'py, PyArray3<u8>>> {
        picture(py, &self.env, title)
    }
}

impl World {
    fn check_id(&self, id: u32) -> PyResult<()> {
        if id >= self.env.n() {
            return Err(PyIndexError::new_err(format!(
                "module {id}: the robot has {} modules",
                self.env.n()
            )));
        }
        Ok(())
    }
}

/// Many worlds of the same options, seeded `seed + i`, stepped together.
#[pyclass(module = "srmr._core")]
struct Batch {
    envs: Vec<Env>,
    n: usize,
}

impl Batch {
    fn check(&self, len: usize, what: &str) -> PyResult<()> {
        if len != self.envs.len() {
            return Err(value_error(format!(
                "{len} {what} for {} worlds",
                self.envs.len()
            )));
        }
        Ok(())
    }
}

#[pymethods]
impl Batch {
    /// `num_envs` copies of `world` (its rules and robot), world i seeded `seed + i`
    /// (`seed`: the one `world` was made with).
    #[new]
    fn new(num_envs: usize, world: PyRef<'_, World>) -> PyResult<Batch> {
        if num_envs == 0 {
            return Err(value_error("num_envs must be at least 1"));
        }
        if matches!(world.env.exec, Execution::Async(_)) {
            return Err(value_error(
                "execution async: the batched API steps synchronous worlds only",
            ));
        }
        let core = &world.env.core;
        let envs = (0..num_envs as u64)
            .map(|i| {
                Env::new(
                    *core.rules(),
                    core.initial().clone(),
                    world.seed.wrapping_add(i),
                    Execution::Sync,
                )
            })
            .collect();
        Ok(Batch {
            envs,
            n: core.modules() as usize,
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    #[getter]
    fn modules(&self) -> usize {
        self.n
    }

    /// Starts an episode in every world; with `seed`, world i's stream starts anew from
    /// `seed + i`. Every module's observation, (num_envs, n).
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<Bound<'py, PyArray2<u32>>> {
        for (i, e) in self.envs.iter_mut().enumerate() {
            e.reset(seed.map(|s| s.wrapping_add(i as u64)));
        }
        self.observations(py)
    }

    /// Every module's observation now, (num_envs, n).
    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<u32>>> {
        let flat: Vec<u32> = self.envs.iter().flat_map(|e| e.observations()).collect();
        PyArray1::from_vec(py, flat).reshape([self.envs.len(), self.n])
    }

    /// One round in every world (actions (num_envs, n) int64 by module id, each taken at
    /// the module's turn in its world's order): `(observations, dx, moved, done)` with
    /// observations after the round, (num_envs, n); done when the episodes are over (all
    /// worlds have the same number of rounds).
    #[allow(clippy::type_complexity)]
    fn step_round<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, i64>,
    ) -> PyResult<(
        Bound<'py, PyArray2<u32>>,
        Bound<'py, PyArray2<i32>>,
        Bound<'py, PyArray2<bool>>,
        bool,
    )> {
        let a = actions.as_array();
        self.check(a.nrows(), "rows of actions")?;
        if a.ncols() != self.n {
            return Err(value_error(format!(
                "{} actions per world for {} modules",
                a.ncols(),
                self.n
            )));
        }
        let (e, n) = (self.envs.len(), self.n);
        let mut moved = vec![false; e * n];
        let mut dx = vec![0i32; e * n];
        let mut obs = Vec::with_capacity(e * n);
        let mut row = vec![0i64; n];
        let mut done = true;
        for (i, env) in self.envs.iter_mut().enumerate() {
            for (k, r) in row.iter_mut().enumerate() {
                *r = a[[i, k]];
            }
            env.round(
                &row,
                &mut moved[i * n..(i + 1) * n],
                &mut dx[i * n..(i + 1) * n],
            )?;
            obs.extend(env.observations());
            done &= env.current()?.is_none();
        }
        Ok((
            PyArray1::from_vec(py, obs).reshape([e, n])?,
            PyArray1::from_vec(py, dx).reshape([e, n])?,
            PyArray1::from_vec(py, moved).reshape([e, n])?,
            done,
        ))
    }

    /// The module whose turn it is in each world and what it sees now: `(modules,
    /// observations)`, (num_envs,) each; module -1 at an episode's end.
    fn turns<'py>(&self, py: Python<'py>) -> PyResult<(Arr1<'py, i64>, Arr1<'py, u32>)> {
        let mut m = Vec::with_capacity(self.envs.len());
        let mut o = Vec::with_capacity(self.envs.len());
        for e in &self.envs {
            match e.current()? {
                Some((id, _)) => {
                    m.push(i64::from(id));
                    o.push(e.core.observe(id));
                }
                None => {
                    m.push(-1);
                    o.push(0);
                }
            }
        }
        Ok((PyArray1::from_vec(py, m), PyArray1::from_vec(py, o)))
    }

    /// In every world the module whose turn it is takes `actions[i]` (int64, (num_envs,)):
    /// `(dx, moved)`, (num_envs,) each; then call `turns()` for the next modules.
    fn step_turn<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<(Arr1<'py, i32>, Arr1<'py, bool>)> {
        let a = actions.as_slice()?;
        self.check(a.len(), "actions")?;
        let mut dx = Vec::with_capacity(a.len());
        let mut moved = Vec::with_capacity(a.len());
        for (env, &ai) in self.envs.iter_mut().zip(a) {
            let ai = env.check_action(ai)?;
            let (_, mv, d) = env.act(ai)?;
            dx.push(d);
            moved.push(mv);
        }
        Ok((PyArray1::from_vec(py, dx), PyArray1::from_vec(py, moved)))
    }

    /// Each world's sum of x now minus at its episode's start, (num_envs,).
    fn sum_x_delta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        PyArray1::from_vec(py, self.envs.iter().map(Env::sum_x_delta).collect())
    }
}

/// The cells an observation index stands for under `observation`, one row per index:
/// (count, 8) for Moore (N NE E SE S SW W NW; 0 empty, 1 module, 2 obstacle), (16, 4)
/// for von Neumann (N E S W). The decoding is `shared::observation::decode`.
#[pyfunction]
fn cells_table<'py>(py: Python<'py>, observation: &str) -> PyResult<Bound<'py, PyArray2<u8>>> {
    let model = ObservationModel::parse(observation).ok_or_else(|| {
        value_error(format!(
            "observation {observation:?}: expected moore2, moore3 or vonneumann"
        ))
    })?;
    let (cols, pick): (usize, &[usize]) = match model {
        ObservationModel::VonNeumann => (4, &[0, 2, 4, 6]),
        _ => (8, &[0, 1, 2, 3, 4, 5, 6, 7]),
    };
    let mut flat = Vec::with_capacity(model.count() * cols);
    for o in 0..model.count() as u32 {
        let c = decode(model, o);
        flat.extend(pick.iter().map(|&i| match c[i] {
            Seen::Empty => 0u8,
            Seen::Module => 1,
            Seen::Obstacle => 2,
        }));
    }
    PyArray1::from_vec(py, flat).reshape([model.count(), cols])
}

/// The name of action index `i` of an action set (`N` ... `NOP`, `HOLD2`, `HOLD4`).
#[pyfunction]
#[pyo3(signature = (i, actions="standard"))]
fn action_name(i: usize, actions: &str) -> PyResult<&'static str> {
    let set = parse_rules("moore2", actions, 1)?.actions;
    if i >= set.count() {
        return Err(value_error(format!(
            "action {i} is not in 0..{}",
            set.count()
        )));
    }
    Ok(set.name(i))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<World>()?;
    m.add_class::<Batch>()?;
    m.add_function(wrap_pyfunction!(cells_table, m)?)?;
    m.add_function(wrap_pyfunction!(action_name, m)?)?;
    m.add_function(wrap_pyfunction!(_world_from_state, m)?)?;
    Ok(())
}
