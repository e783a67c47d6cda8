//! The MuJoCo wrapper's accessors on the kitchen model.

mod common;

use common::*;
use kitchen_sac::env::kitchen::Task;
use kitchen_sac::env::Environment;
use kitchen_sac::sim::{Data, JointKind};

#[test]
fn named_lookups_and_site_jacobian_agree_with_finite_differences() {
    let mut env = kitchen(gymnasium(vec![Task::Microwave]).without_noise());
    env.reset(Some(0));
    let model = env.kitchen().model().clone();
    assert_eq!((model.nq(), model.nv(), model.nu(), model.njnt()), (30, 29, 9, 24));
    let kettle = model.joint("kettle").unwrap();
    assert_eq!((kettle.kind, kettle.qpos_range(), kettle.dof_range()), (JointKind::Free, 23..30, 23..29));
    assert!(model.joint("no such joint").unwrap_err().to_string().contains("no joint named \"no such joint\""));
    let site = model.site("end_effector").unwrap();
    assert!(model.site("nowhere").is_err());
    let gains: Vec<f64> = (0..9).map(|i| model.actuator_gain(i)).collect();
    assert_eq!(gains, vec![870.0, 870.0, 870.0, 870.0, 120.0, 120.0, 120.0, 500.0, 500.0]);

    let mut data = Data::new(model.clone());
    let qpos = env.data().qpos().to_vec();
    let qvel = vec![0.0; model.nv()];
    data.set_state(&qpos, &qvel).unwrap();
    let base = data.site_xpos(site);
    let (jacp, _) = data.jac_site(site);
    assert_eq!(jacp.len(), 3 * model.nv());
    // Moving joint j by h moves the site by about jacp[:, j]·h.
    let h = 1e-6;
    for joint in 0..7 {
        let mut moved = qpos.clone();
        moved[joint] += h;
        data.set_state(&moved, &qvel).unwrap();
        let p = data.site_xpos(site);
        for axis in 0..3 {
            let numeric = (p[axis] - base[axis]) / h;
            let analytic = jacp[axis * model.nv() + joint];
            assert!((numeric - analytic).abs() < 1e-4, "joint {joint}, axis {axis}: {numeric} vs {analytic}");
        }
    }
    let rotation = data.site_xmat(site);
    let det = rotation[0] * (rotation[4] * rotation[8] - rotation[5] * rotation[7])
        - rotation[1] * (rotation[3] * rotation[8] - rotation[5] * rotation[6])
        + rotation[2] * (rotation[3] * rotation[7] - rotation[4] * rotation[6]);
    assert!((det - 1.0).abs() < 1e-9, "site orientation is a rotation");
    assert!(data.qfrc_bias().iter().all(|f| f.is_finite()));
    let copy = data.clone();
    assert_eq!(copy.qpos(), data.qpos());
}

/// The backend is the one this build was made for, says so, and is found without
/// `LD_LIBRARY_PATH` (the binary's run path or the system's library folder).
#[test]
fn the_backend_is_the_one_built_for_and_found_without_ld_library_path() {
    let backend = kitchen_sac::sim::backend();
    eprintln!("backend: {backend}");
    kitchen_sac::sim::check_version().unwrap();
    if !cfg!(feature = "regenerate-bindings") {
        let expected = if cfg!(feature = "mujoco-3") { "MuJoCo 3.3.7 (PyPI wheel)" } else { "MuJoCo 2.2.2 (Debian libmujoco-dev)" };
        assert_eq!(backend, expected);
    }
    // The library this process mapped: the wheel's under third_party/ for the 3.x backend.
    let maps = std::fs::read_to_string("/proc/self/maps").unwrap();
    let mapped: Vec<&str> = maps.lines().filter_map(|l| l.split_whitespace().nth(5)).filter(|p| p.contains("libmujoco.so")).collect();
    eprintln!("mapped: {:?}", mapped.first());
    assert!(!mapped.is_empty(), "a libmujoco is mapped");
    if cfg!(feature = "mujoco-3") && std::env::var_os("MUJOCO_LIB_DIR").is_none() {
        assert!(mapped.iter().all(|p| p.ends_with("third_party/mujoco-3.3.7/lib/libmujoco.so.3.3.7")), "{mapped:?}");
    }
    // The binary starts (its libmujoco is found) with no LD_LIBRARY_PATH at all.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_kitchen-sac")).arg("--help").env_remove("LD_LIBRARY_PATH").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}
