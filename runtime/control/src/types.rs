//! Small vocabulary types of the controller.

/// Locomotion mode of the planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Stand,
    Step,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Stand => "stand",
            Mode::Step => "step",
        }
    }
}

/// Which foot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

impl Side {
    /// Index of this foot in `[left, right]` arrays (feet, contact flags, contact points).
    pub fn index(self) -> usize {
        match self {
            Side::Left => 0,
            Side::Right => 1,
        }
    }

    pub fn other(self) -> Side {
        match self {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }
}
