//! What the controller measures, decoded from the robot's packet: motor and joint encoders and
//! the IMU, all joint quantities on the output (joint) side.

use crate::robot::NU;
use cassie_abi::CassieOut;

/// The robot's measurements in plain arrays (no allocation). Angles in radians, rates in rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensors {
    /// Controller time of the sample, seconds.
    pub t_s: f64,
    /// Motor positions (drive `position`, output side), motor order.
    pub motor_pos: [f64; NU],
    /// Motor velocities (drive `velocity`; the drive filters its encoder).
    pub motor_vel: [f64; NU],
    /// Joint encoders (shin, tarsus, foot joint; left then right).
    pub joint_pos: [f64; 6],
    /// Joint encoder velocities.
    pub joint_vel: [f64; 6],
    /// IMU orientation world_R_imu as a quaternion (w, x, y, z).
    pub imu_quat: [f64; 4],
    /// Gyro: angular velocity in the IMU (pelvis) frame.
    pub gyro: [f64; 3],
    /// Accelerometer: specific force at the IMU in its frame (reads +9.81 up at rest).
    pub accel: [f64; 3],
}

impl Default for Sensors {
    fn default() -> Self {
        Sensors {
            t_s: 0.0,
            motor_pos: [0.0; NU],
            motor_vel: [0.0; NU],
            joint_pos: [0.0; 6],
            joint_vel: [0.0; 6],
            imu_quat: [1.0, 0.0, 0.0, 0.0],
            gyro: [0.0; 3],
            accel: [0.0; 3],
        }
    }
}

impl Sensors {
    /// The measurements of a decoded `cassie_out_t` at controller time `t_s`.
    pub fn from_packet(out: &CassieOut, t_s: f64) -> Sensors {
        let mut s = Sensors {
            t_s,
            ..Sensors::default()
        };
        for (leg_index, leg) in out.legs().into_iter().enumerate() {
            for (j, d) in leg.drives().into_iter().enumerate() {
                s.motor_pos[5 * leg_index + j] = d.position;
                s.motor_vel[5 * leg_index + j] = d.velocity;
            }
            for (j, e) in leg.joints().into_iter().enumerate() {
                s.joint_pos[3 * leg_index + j] = e.position;
                s.joint_vel[3 * leg_index + j] = e.velocity;
            }
        }
        let vn = &out.pelvis.vector_nav;
        s.imu_quat = vn.orientation;
        s.gyro = vn.angular_velocity;
        s.accel = vn.linear_acceleration;
        s
    }
}
