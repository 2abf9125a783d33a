//! The counter sees allocations (so a zero-allocation check built on it can fail), on the
//! thread that made them only.

#[global_allocator]
static GLOBAL: inclino_testkit::CountingAllocator = inclino_testkit::CountingAllocator;

use inclino_testkit::allocations_on_this_thread;

#[test]
fn allocations_are_counted_per_thread() {
    let before = allocations_on_this_thread();
    let v: Vec<u64> = Vec::with_capacity(16);
    std::hint::black_box(&v);
    let mut s = String::with_capacity(1);
    s.push_str("grows past its capacity");
    std::hint::black_box(&s);
    assert_eq!(
        allocations_on_this_thread() - before,
        3,
        "alloc, alloc, realloc"
    );
    let start = allocations_on_this_thread();
    std::thread::spawn(|| std::hint::black_box(vec![1u8; 64]))
        .join()
        .unwrap();
    let spawn_cost = allocations_on_this_thread() - start;
    // Spawning allocates here (the thread's handle); the other thread's vector does not
    // count here: the same spawn without it costs the same.
    let start = allocations_on_this_thread();
    std::thread::spawn(|| ()).join().unwrap();
    assert_eq!(allocations_on_this_thread() - start, spawn_cost);
}
