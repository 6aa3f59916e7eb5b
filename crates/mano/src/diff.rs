//! What a planner drives: any differentiable hand — a MANO-topology [`HandLayer`] or a
//! URDF robot hand — as poses in, posed points out.

use tch::{Device, Kind, Tensor};

use crate::{HandLayer, ManoError, fused::FusedHand};

/// A hand posed by the planners' [`DiffHand::pose`].
pub struct Posed {
    /// `[..., V, 3]` points on the hand's surface, metres (what the penetration and
    /// attraction costs take).
    pub vertices: Tensor,
    /// `[..., J, 3]` points that move with the links (MANO's 16 joints; a robot's link
    /// origins and two palm markers): what [`DiffHand::palm`] and C_smooth take.
    pub joints: Tensor,
}

/// A differentiable hand as the planners see it. A pose is `[..., P]`: wrist
/// translation (3), wrist axis-angle (3), then the hand's own values (MANO's 45 finger
/// axis-angles, a robot's joint angles).
pub trait DiffHand {
    fn kind(&self) -> Kind;
    fn device(&self) -> Device;
    /// Values per pose, P.
    fn pose_dim(&self) -> i64;
    /// The forward pass on poses `[..., P]`, differentiable.
    fn pose(&self, pose: &Tensor) -> Result<Posed, ManoError>;
    /// Palm centre and unit normal (out of the palm side), `[..., 3]` each, of posed
    /// joints `[..., J, 3]`; differentiable.
    fn palm(&self, joints: &Tensor) -> (Tensor, Tensor);
    /// `[J, 3]` joints of the zero pose.
    fn rest_joints(&self) -> &Tensor;
    /// The point the wrist's axis-angle turns the zero-pose hand about, `[3]`.
    fn wrist_centre(&self) -> Tensor;
    /// Unit outward normals of posed vertices `[..., V, 3]`, differentiable; an error
    /// for a hand that has none to give.
    fn vertex_normals(&self, vertices: &Tensor) -> Result<Tensor, ManoError>;
    /// Lower and upper bounds `[P]` of a pose's values (±∞ where unbounded), which a
    /// planner keeps its refined targets within; `None`: no bounds (MANO's axis-angles).
    fn pose_limits(&self) -> Option<(Tensor, Tensor)> {
        None
    }
    /// The same pass written out on the CPU, with its backward deferred
    /// ([`crate::fused`]), where this hand has one.
    fn fused(&self) -> Option<&FusedHand> {
        None
    }
    /// Points inside the hand along its bones, `[..., N, 3]`, of posed joints
    /// `[..., J, 3]` and vertices `[..., V, 3]` ([`HandLayer::skeleton`]),
    /// differentiable; `None` for a hand without one.
    fn skeleton(&self, _joints: &Tensor, _vertices: &Tensor) -> Option<Tensor> {
        None
    }
}

impl DiffHand for HandLayer {
    fn kind(&self) -> Kind {
        HandLayer::kind(self)
    }
    fn device(&self) -> Device {
        HandLayer::device(self)
    }
    fn pose_dim(&self) -> i64 {
        51
    }
    fn pose(&self, pose: &Tensor) -> Result<Posed, ManoError> {
        let out = self.forward_pose(pose)?;
        Ok(Posed {
            vertices: out.vertices,
            joints: out.joints,
        })
    }
    fn palm(&self, joints: &Tensor) -> (Tensor, Tensor) {
        HandLayer::palm(joints)
    }
    fn rest_joints(&self) -> &Tensor {
        HandLayer::rest_joints(self)
    }
    fn wrist_centre(&self) -> Tensor {
        HandLayer::rest_joints(self).get(0)
    }
    fn vertex_normals(&self, vertices: &Tensor) -> Result<Tensor, ManoError> {
        Ok(HandLayer::vertex_normals(self, vertices))
    }
    fn fused(&self) -> Option<&FusedHand> {
        HandLayer::fused(self)
    }
    fn skeleton(&self, joints: &Tensor, vertices: &Tensor) -> Option<Tensor> {
        Some(HandLayer::skeleton(self, joints, vertices))
    }
}
