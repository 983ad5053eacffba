import numpy as np
import pytest

from calib.utils import se3


def test_rotations_hand_computed():
    R = se3.rot_z(np.pi / 2)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(se3.rot_x(np.pi / 2) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(se3.rot_y(np.pi / 2) @ [0, 0, 1], [1, 0, 0], atol=1e-15)


def test_mdh_transform_matches_product_of_elementary_motions():
    rng = np.random.default_rng(1)
    for _ in range(5):
        al, a, th, d = rng.normal(size=4)
        Dx = se3.make_T(p=[a, 0, 0])
        Dz = se3.make_T(p=[0, 0, d])
        T = se3.make_T(se3.rot_x(al)) @ Dx @ se3.make_T(se3.rot_z(th)) @ Dz
        np.testing.assert_allclose(se3.mdh_transform(al, a, th, d), T, atol=1e-14)


def test_inverse_and_quaternion_roundtrip():
    rng = np.random.default_rng(2)
    w = rng.normal(size=(10, 3))
    T = se3.make_T(se3.exp_so3(w), rng.normal(size=(10, 3)) * 100)
    np.testing.assert_allclose(se3.inv(T) @ T, np.broadcast_to(np.eye(4), T.shape), atol=1e-12)
    q = se3.quat_wxyz_from_matrix(T[:, :3, :3])
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(se3.matrix_from_quat_wxyz(q), T[:, :3, :3], atol=1e-14)
    # a 90 degree turn about z is (cos 45, 0, 0, sin 45) scalar first
    np.testing.assert_allclose(
        se3.quat_wxyz_from_matrix(se3.rot_z(np.pi / 2)), [np.sqrt(0.5), 0, 0, np.sqrt(0.5)]
    )


def test_pose_error_is_frame_k_motion():
    T = se3.make_T(se3.rot_z(0.3), [10.0, 20.0, 30.0])
    xi_v, xi_w = np.array([0.1, -0.2, 0.3]), np.array([0.0, 0.0, 0.01])
    T_meas = T @ se3.make_T(se3.exp_so3(xi_w), xi_v)
    np.testing.assert_allclose(se3.pose_error(T, T_meas), np.r_[xi_v, xi_w], atol=1e-14)


def test_pose_error_jacobian_correction_matches_finite_differences():
    rng = np.random.default_rng(3)
    T_meas = se3.make_T(se3.exp_so3(rng.normal(size=3) * 0.3), rng.normal(size=3) * 5)

    def T_of(x):  # model pose moved by a body twist x
        return se3.make_T(se3.exp_so3(x[3:]), x[:3])

    x0 = rng.normal(size=6) * 0.2
    T0 = T_of(x0)
    # twist Jacobian of T_of at x0: numerically, then compare the corrected derivative
    h = 1e-6
    J_tw = np.zeros((6, 6))
    dE = np.zeros((6, 6))
    for i in range(6):
        e = np.zeros(6)
        e[i] = h
        J_tw[:, i] = (se3.pose_error(T0, T_of(x0 + e)) - se3.pose_error(T0, T_of(x0 - e))) / (2 * h)
        dE[:, i] = (se3.pose_error(T_of(x0 + e), T_meas) - se3.pose_error(T_of(x0 - e), T_meas)) / (
            2 * h
        )
    err = se3.pose_error(T0, T_meas)
    np.testing.assert_allclose(se3.pose_error_jacobian_correction(err, J_tw), dE, atol=1e-7)


def test_adjoint_maps_twists():
    rng = np.random.default_rng(4)
    X = se3.make_T(se3.exp_so3(rng.normal(size=3)), rng.normal(size=3))
    xi = rng.normal(size=6) * 1e-7
    # X exp(xi) = exp(Ad_X xi) X  to first order
    lhs = X @ se3.make_T(se3.exp_so3(xi[3:]), xi[:3])
    rhs_twist = se3.adjoint(X) @ xi
    rhs = se3.make_T(se3.exp_so3(rhs_twist[3:]), rhs_twist[:3]) @ X
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)


def test_chordal_mean_of_symmetric_rotations_is_centre():
    R0 = se3.exp_so3(np.array([0.2, -0.1, 0.4]))
    d = np.array([[0.01, 0, 0], [-0.01, 0, 0], [0, 0.02, 0], [0, -0.02, 0]])
    Rs = R0 @ se3.exp_so3(d)
    np.testing.assert_allclose(se3.chordal_mean_rotation(Rs), R0, atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 0.5, 3.0])
def test_log_exp_so3(angle):
    w = np.array([1.0, 2.0, -2.0]) / 3.0 * angle
    np.testing.assert_allclose(se3.log_so3(se3.exp_so3(w)), w, atol=1e-15)
