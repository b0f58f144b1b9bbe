//! The inference worker: one thread owns the policy and answers jobs in arrival order, the jobs
//! that queued while it was busy together.
//!
//! Network tasks never run the model. Each connection has at most one job in flight (the
//! protocol is request-reply). The worker takes every job waiting (up to `max_batch`) into one
//! batched inference ([`DiffusionPolicy::act_batch`]: one encoder call, one reverse process,
//! each request's noise from its own connection's RNG and its history kept apart), so with N
//! clients a request waits for at most one batch before its own, and replies per second grow
//! with the clients. A lone request runs alone, as before batching. A panic inside a batch is
//! retried request by request, so it fails the request that caused it only; the worker goes
//! on, and [`InferenceQueue::is_alive`] (what `/healthz` reports) turns false only if the
//! thread itself ends.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::thread::JoinHandle;
use std::time::Instant;

use rand::RngCore;
use rand_chacha::ChaCha8Rng;
use sp_policy::{DiffusionPolicy, ObsHistory};
use tokio::sync::oneshot;

use crate::ServeError;

/// Executable actions (Ta, Da) and the time inference took.
#[derive(Debug, Clone)]
pub struct Inference {
    pub actions: Vec<Vec<f32>>,
    /// The whole batch's inference time.
    pub infer_ms: f64,
    /// Requests answered by the same inference (1 when it ran alone).
    pub batch_size: usize,
}

/// What a job gives back: its result, the RNG advanced, and the history with its frames'
/// encoder features.
#[derive(Debug)]
pub struct Answer {
    pub result: Result<Inference, String>,
    pub rng: ChaCha8Rng,
    pub history: ObsHistory,
}

struct Job {
    history: ObsHistory,
    rng: ChaCha8Rng,
    reply: oneshot::Sender<Answer>,
}

/// A handle to the worker thread; cloned by every connection.
#[derive(Clone)]
pub struct InferenceQueue {
    jobs: mpsc::Sender<Job>,
    alive: Arc<AtomicBool>,
}

/// Requests a worker takes into one batched inference by default.
pub const DEFAULT_MAX_BATCH: usize = 8;

/// What the worker runs for each batch of jobs: for each, executable actions for its history
/// (which keeps the encoder features of its frames for the connection's next request), or why
/// not.
type Act = Box<dyn FnMut(&mut [Job]) -> Vec<Result<Vec<Vec<f32>>, String>> + Send>;

/// Marks the worker gone when its thread ends, however it ends.
struct AliveGuard(Arc<AtomicBool>);

impl Drop for AliveGuard {
    fn drop(&mut self) {
        self.0.store(false, Ordering::SeqCst);
    }
}

/// The text of a panic's payload.
fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// One answer per job. A panic fails the job that caused it: a batch that panics is run again
/// job by job.
fn run_batch(act: &mut Act, batch: &mut [Job]) -> Vec<Result<Vec<Vec<f32>>, String>> {
    let panicked = |payload: Box<dyn std::any::Any + Send>| {
        format!("the policy panicked: {}", panic_text(payload.as_ref()))
    };
    match catch_unwind(AssertUnwindSafe(|| act(batch))) {
        Ok(results) => results,
        Err(payload) if batch.len() == 1 => vec![Err(panicked(payload))],
        Err(_) => batch
            .iter_mut()
            .map(|job| match catch_unwind(AssertUnwindSafe(|| act(std::slice::from_mut(job)))) {
                Ok(mut results) => results.pop().unwrap_or_else(|| Err("no answer".into())),
                Err(payload) => Err(panicked(payload)),
            })
            .collect(),
    }
}

impl InferenceQueue {
    /// Starts the worker thread that owns `policy`, batching up to `max_batch` (at least 1)
    /// queued requests.
    pub fn start(policy: DiffusionPolicy, max_batch: usize) -> Result<(Self, JoinHandle<()>), ServeError> {
        let act: Act = Box::new(move |jobs: &mut [Job]| {
            let (mut histories, mut rngs): (Vec<&mut ObsHistory>, Vec<&mut dyn RngCore>) = jobs
                .iter_mut()
                .map(|job| (&mut job.history, &mut job.rng as &mut dyn RngCore))
                .unzip();
            policy
                .act_batch(&mut histories, &mut rngs)
                .into_iter()
                .map(|answer| answer.map_err(|e| e.to_string()))
                .collect()
        });
        Self::start_with(act, max_batch)
    }

    fn start_with(mut act: Act, max_batch: usize) -> Result<(Self, JoinHandle<()>), ServeError> {
        let (jobs, inbox) = mpsc::channel::<Job>();
        let alive = Arc::new(AtomicBool::new(true));
        let guard = AliveGuard(alive.clone());
        let handle = std::thread::Builder::new()
            .name("inference".into())
            .spawn(move || {
                let _guard = guard;
                while let Ok(first) = inbox.recv() {
                    let mut batch = vec![first];
                    while batch.len() < max_batch.max(1)
                        && let Ok(job) = inbox.try_recv()
                    {
                        batch.push(job);
                    }
                    let started = Instant::now();
                    let results = run_batch(&mut act, &mut batch);
                    let (infer_ms, batch_size) = (started.elapsed().as_secs_f64() * 1e3, batch.len());
                    for (job, result) in batch.into_iter().zip(results) {
                        let _ = job.reply.send(Answer {
                            result: result.map(|actions| Inference {
                                actions,
                                infer_ms,
                                batch_size,
                            }),
                            rng: job.rng,
                            history: job.history,
                        });
                    }
                }
            })
            .map_err(|source| ServeError::Io {
                what: "starting the inference thread".into(),
                source,
            })?;
        Ok((Self { jobs, alive }, handle))
    }

    /// Whether the worker thread still takes jobs.
    pub fn is_alive(&self) -> bool {
        self.alive.load(Ordering::SeqCst)
    }

    /// Queues one inference and waits for it; the RNG comes back advanced and the history with
    /// its frames' features.
    pub async fn infer(&self, history: ObsHistory, rng: ChaCha8Rng) -> Result<Answer, ServeError> {
        let (reply, answer) = oneshot::channel();
        self.jobs
            .send(Job { history, rng, reply })
            .map_err(|_| ServeError::WorkerGone)?;
        answer.await.map_err(|_| ServeError::WorkerGone)
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex;
    use std::time::Duration;

    use rand::SeedableRng;

    use super::*;

    /// One job whose RNG seed is `seed` repeated (the act closures read it back).
    fn ask(queue: &InferenceQueue, seed: u8) -> Answer {
        let runtime = tokio::runtime::Builder::new_current_thread().build().unwrap();
        runtime
            .block_on(queue.infer(ObsHistory::new(2), ChaCha8Rng::from_seed([seed; 32])))
            .unwrap()
    }

    #[test]
    fn a_panicking_inference_fails_its_request_and_the_worker_goes_on() {
        let mut calls = 0;
        let act: Act = Box::new(move |jobs: &mut [Job]| {
            calls += 1;
            if calls == 1 {
                panic!("bad tensor shape");
            }
            jobs.iter().map(|_| Ok(vec![vec![1.0, 2.0]])).collect()
        });
        let (queue, _worker) = InferenceQueue::start_with(act, DEFAULT_MAX_BATCH).unwrap();
        let first = ask(&queue, 0).result;
        assert!(first.unwrap_err().contains("panicked: bad tensor shape"));
        assert!(queue.is_alive());
        let second = ask(&queue, 0).result.unwrap();
        assert_eq!(second.actions, vec![vec![1.0, 2.0]]);
        assert_eq!(second.batch_size, 1);
    }

    /// The first job holds the worker until three more have queued: they are answered by one
    /// batch, in which the job seeded 13 panics and fails alone.
    #[test]
    fn jobs_that_queue_are_batched_and_a_panic_fails_only_its_own() {
        let (started_tx, started_rx) = mpsc::channel::<()>();
        let (release_tx, release_rx) = mpsc::channel::<()>();
        let sizes = Arc::new(Mutex::new(Vec::new()));
        let seen = sizes.clone();
        let act: Act = Box::new(move |jobs: &mut [Job]| {
            seen.lock().unwrap().push(jobs.len());
            if seen.lock().unwrap().len() == 1 {
                started_tx.send(()).unwrap();
                release_rx.recv().unwrap();
            }
            if jobs.iter().any(|job| job.rng.get_seed()[0] == 13) {
                panic!("request 13 is malformed");
            }
            jobs.iter().map(|job| Ok(vec![vec![f32::from(job.rng.get_seed()[0])]])).collect()
        });
        let (queue, _worker) = InferenceQueue::start_with(act, DEFAULT_MAX_BATCH).unwrap();
        let ask_in_thread = |seed: u8| {
            let queue = queue.clone();
            std::thread::spawn(move || ask(&queue, seed))
        };
        let first = ask_in_thread(1);
        started_rx.recv().unwrap();
        let later: Vec<_> = [2, 13, 4].into_iter().map(ask_in_thread).collect();
        // The three are queued once the worker's channel holds them; give their threads time.
        std::thread::sleep(Duration::from_millis(300));
        release_tx.send(()).unwrap();
        assert_eq!(first.join().unwrap().result.unwrap().batch_size, 1);
        let answers: Vec<Answer> = later.into_iter().map(|t| t.join().unwrap()).collect();
        assert_eq!(answers[0].result.as_ref().unwrap().actions, vec![vec![2.0]]);
        assert!(answers[1].result.as_ref().unwrap_err().contains("request 13 is malformed"));
        assert_eq!(answers[2].result.as_ref().unwrap().actions, vec![vec![4.0]]);
        // [first alone, the three together (panicked), then each of the three again alone]
        assert_eq!(*sizes.lock().unwrap(), vec![1, 3, 1, 1, 1]);
        assert_eq!(answers[0].result.as_ref().unwrap().batch_size, 3);
    }

    #[test]
    fn the_queue_reports_a_worker_that_is_gone() {
        let act: Act = Box::new(|jobs: &mut [Job]| jobs.iter().map(|_| Ok(Vec::new())).collect());
        let (queue, worker) = InferenceQueue::start_with(act, 1).unwrap();
        assert!(queue.is_alive());
        // Dropping every sender ends the worker's loop, as a dead thread would.
        let alive = queue.alive.clone();
        drop(queue);
        worker.join().unwrap();
        assert!(!alive.load(Ordering::SeqCst));
    }
}
