//! The rt-loop does not allocate inside a look-and-move cycle: the only allocations on its
//! thread between the start and the end of a cycle are iceoryx2 0.10's one small shared-state
//! allocation per published sample (inside `Publisher::loan_uninit`), so their count must equal
//! the samples published in the cycle, and each must be small.
//!
//! The real peer processes' libraries (simulated robot, camera, sim-perception,
//! spline-optimiser) run in threads of this test process and talk to the rt-loop over real
//! iceoryx2 inter-process services. A counting global allocator counts the allocations made on
//! the rt-loop's thread between the start and the end of every cycle (the scheduler's `Mark`s);
//! the peers allocate freely on their own threads, which are not counted.
//! Between polls the rt-loop blocks on the wake-up events that the peers notify
//! (`dlo_ipc::wake`), and notifies its own after it sends: the count covers those waits and
//! notifications too.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use dlo_graph::config::{
    CameraSection, Deadlines, GraphSection, MethodSection, PerceptionSection, RobotSection,
    RtLoopSection, SimSection,
};
use dlo_graph::GraphConfig;
use dlo_ipc::convert::pose_to_wire;
use dlo_ipc::GraphNode;
use hsr_sim::layout::{Scene, SceneSpec};
use hsr_sim::rig::Rig;
use nalgebra::Point3;
use rt_loop::{Mark, Ports, Scheduler, Settings, Verdict};

struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
}
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static LARGEST: AtomicUsize = AtomicUsize::new(0);

fn count(size: usize) {
    if ARMED.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        LARGEST.fetch_max(size, Ordering::SeqCst);
    }
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count(layout.size());
        // SAFETY: the caller's contract is passed on unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count(layout.size());
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count(new_size);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn config(prefix: &str) -> GraphConfig {
    let scene_id = "cable-black-arc-s3";
    let scene = Scene::generate(SceneSpec::parse_id(scene_id).unwrap());
    let centre = Point3::new(
        scene.table.centre.x,
        scene.table.centre.y,
        scene.table.height_m,
    );
    GraphConfig {
        graph: GraphSection::new(prefix, 7),
        method: MethodSection {
            config: "thesis".into(),
        },
        rt_loop: RtLoopSection {
            second_view: pose_to_wire(&Rig::default().second_palm(centre)).into(),
            workspace_min: [-0.05, -0.65, 0.25],
            workspace_max: [1.15, 0.65, 1.4],
            max_pose_age_ms: 20_000,
            deadlines: Deadlines::simulator(),
            perception_retries: 1,
        },
        camera: CameraSection::Sim,
        perception: PerceptionSection::Emulated,
        robot: Some(RobotSection::Sim),
        sim: Some(SimSection {
            scene: scene_id.into(),
            perception: "exact".into(),
            robot: "hsr".into(),
            image_divisor: 1,
        }),
        record: None,
        ros: Default::default(),
    }
}

#[test]
fn no_allocation_inside_a_cycle() {
    let prefix = format!("dlot_{}_noalloc_", std::process::id());
    let config = config(&prefix);
    let node = GraphNode::new(&prefix, "rt-loop").unwrap();
    let ports = Ports::new(&node).unwrap();
    let mut peers = Vec::new();
    {
        let c = config.clone();
        peers.push(std::thread::spawn(move || {
            spline_optimiser::run(&c)
                .map(|_| ())
                .map_err(|e| e.to_string())
        }));
        let c = config.clone();
        peers.push(std::thread::spawn(move || {
            sim_perception::run(&c)
                .map(|_| ())
                .map_err(|e| e.to_string())
        }));
        let c = config.clone();
        peers.push(std::thread::spawn(move || {
            camera_capture::run(&c)
                .map(|_| ())
                .map_err(|e| e.to_string())
        }));
    }
    let start = Instant::now();
    loop {
        let alive = dlo_ipc::graph::nodes(&prefix).unwrap().alive;
        if alive.len() == 4 || start.elapsed() > Duration::from_secs(20) {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(200));
    {
        let c = config.clone();
        peers.push(std::thread::spawn(move || {
            sim_robot::run(&c).map(|_| ()).map_err(|e| e.to_string())
        }));
    }
    let mut scheduler = Scheduler::new(&ports, &config.rt_loop, Settings::of(&config).unwrap());
    let mut cycles = 0;
    let mut published_in_cycles = 0;
    let mut at_start = 0;
    let verdict = scheduler.episode(&mut |mark| match mark {
        Mark::CycleStart { published, .. } => {
            at_start = published;
            ARMED.with(|a| a.set(true));
        }
        Mark::CycleEnd { published, .. } => {
            ARMED.with(|a| a.set(false));
            cycles += 1;
            published_in_cycles += published - at_start;
        }
    });
    ARMED.with(|a| a.set(false));
    dlo_ipc::stop::request();
    for p in peers {
        p.join().unwrap().unwrap();
    }
    drop(ports);
    drop(node);
    let _ = dlo_ipc::graph::cleanup(&prefix);
    assert!(matches!(verdict, Verdict::Grasped { .. }), "{verdict:?}");
    assert_eq!(cycles, 4, "all four cycles ran");
    // Per cycle: plan, move command, move, capture, perceive, optimise and cycle events.
    assert_eq!(published_in_cycles, 4 * 7);
    assert_eq!(
        ALLOCATIONS.load(Ordering::SeqCst) as u64,
        published_in_cycles,
        "allocations inside the cycles beyond iceoryx2's one per published sample"
    );
    let largest = LARGEST.load(Ordering::SeqCst);
    assert!(
        largest <= 256,
        "an allocation of {largest} bytes inside a cycle"
    );
    assert!(dlo_ipc::graph::leftovers(&prefix).is_empty());
}
