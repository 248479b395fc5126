//! Simulation of Cassie for the controller: the plants (MuJoCo Cassie behind Cassie's packet
//! interface, the reduced LIPM), the scripted world (obstacles, pushes), one run loop for both
//! plants, and the UDP simulator server that serves MuJoCo Cassie the way Agility's simulator
//! does, with seeded fault injection on the packets it sends (`faults`); the paper's Table I grid
//! and the push table, run in parallel (`table1`, `pushes`, both on `parallel`); videos and
//! snapshot strips of MuJoCo runs (`capture`).

pub mod backend;
pub mod capture;
pub mod faults;
pub mod lipm;
pub mod mujoco_sim;
pub mod parallel;
pub mod pushes;
pub mod robot_io;
pub mod run;
pub mod server;
pub mod table1;
pub mod vn100;
pub mod whole_body;

pub use backend::RunError;
pub use run::{simulate, simulate_with_capture, simulate_with_snapshot, summarize, write_outputs};
