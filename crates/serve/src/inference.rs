//! The inference workers: threads that share the policy and answer jobs in arrival order, the
//! jobs that queued while they were busy together.
//!
//! Network tasks never run the model. Each connection has at most one job in flight (the
//! protocol is request-reply). A free worker takes every job waiting (up to `max_batch`) into
//! one batched inference ([`DiffusionPolicy::act_batch`]: one encoder call, one reverse
//! process, each request's noise from its own connection's RNG and its history kept apart), so
//! replies per second grow with the clients. burn's CPU backend keeps about one core busy on
//! one inference of these models, so there is a worker per core by default: two clients are
//! answered at once on two cores. A lone request runs alone on one worker, as before. A panic
//! inside a batch is retried request by request, so it fails the request that caused it only;
//! the worker goes on, and [`InferenceQueue::is_alive`] (what `/healthz` reports) turns false
//! only if a worker thread itself ends.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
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

/// A handle to the worker threads; cloned by every connection.
#[derive(Clone)]
pub struct InferenceQueue {
    jobs: mpsc::Sender<Job>,
    alive: Arc<AtomicBool>,
}

/// Requests a worker takes into one batched inference by default.
pub const DEFAULT_MAX_BATCH: usize = 8;

/// Inference workers by default: one per core.
pub fn default_workers() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// How the workers run: threads, and the most jobs one inference takes.
#[derive(Debug, Clone, Copy)]
pub struct Workers {
    pub threads: usize,
    pub max_batch: usize,
}

/// What a worker runs for each batch of jobs: for each, executable actions for its history
/// (which keeps the encoder features of its frames for the connection's next request), or why
/// not. Shared by every worker.
type Act = Arc<ActFn>;
type ActFn = dyn Fn(&mut [Job]) -> Vec<Result<Vec<Vec<f32>>, String>> + Send + Sync;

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

/// The next jobs for a free worker: waits for one, then takes those already queued behind it
/// (up to `max_batch` in all); `None` once every sender is gone. One worker waits at a time.
fn next_batch(inbox: &Mutex<mpsc::Receiver<Job>>, max_batch: usize) -> Option<Vec<Job>> {
    let inbox = inbox.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let mut batch = vec![inbox.recv().ok()?];
    while batch.len() < max_batch
        && let Ok(job) = inbox.try_recv()
    {
        batch.push(job);
    }
    Some(batch)
}

/// One answer per job. A panic fails the job that caused it: a batch that panics is run again
/// job by job.
fn run_batch(act: &ActFn, batch: &mut [Job]) -> Vec<Result<Vec<Vec<f32>>, String>> {
    let panicked = |payload: Box<dyn std::any::Any + Send>| {
        format!("the policy panicked: {}", panic_text(payload.as_ref()))
    };
    match catch_unwind(AssertUnwindSafe(|| act(batch))) {
        Ok(results) => results,
        Err(payload) if batch.len() == 1 => vec![Err(panicked(payload))],
        Err(_) => batch
            .iter_mut()
            .map(
                |job| match catch_unwind(AssertUnwindSafe(|| act(std::slice::from_mut(job)))) {
                    Ok(mut results) => results.pop().unwrap_or_else(|| Err("no answer".into())),
                    Err(payload) => Err(panicked(payload)),
                },
            )
            .collect(),
    }
}

impl InferenceQueue {
    /// Starts the worker threads that share `policy`.
    pub fn start(
        policy: DiffusionPolicy,
        workers: Workers,
    ) -> Result<(Self, Vec<JoinHandle<()>>), ServeError> {
        let act: Act = Arc::new(move |jobs: &mut [Job]| {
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
        Self::start_with(act, workers)
    }

    fn start_with(act: Act, workers: Workers) -> Result<(Self, Vec<JoinHandle<()>>), ServeError> {
        let (jobs, inbox) = mpsc::channel::<Job>();
        let inbox = Arc::new(Mutex::new(inbox));
        let alive = Arc::new(AtomicBool::new(true));
        let max_batch = workers.max_batch.max(1);
        let handles = (0..workers.threads.max(1))
            .map(|k| {
                let (act, inbox, guard) = (act.clone(), inbox.clone(), AliveGuard(alive.clone()));
                std::thread::Builder::new()
                    .name(format!("inference-{k}"))
                    .spawn(move || {
                        let _guard = guard;
                        while let Some(mut batch) = next_batch(&inbox, max_batch) {
                            let started = Instant::now();
                            let results = run_batch(act.as_ref(), &mut batch);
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
                        what: "starting an inference thread".into(),
                        source,
                    })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok((Self { jobs, alive }, handles))
    }

    /// Whether every worker thread still takes jobs.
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

    const ONE_WORKER: Workers = Workers {
        threads: 1,
        max_batch: DEFAULT_MAX_BATCH,
    };

    #[test]
    fn a_panicking_inference_fails_its_request_and_the_worker_goes_on() {
        let calls = std::sync::atomic::AtomicUsize::new(0);
        let act: Act = Arc::new(move |jobs: &mut [Job]| {
            if calls.fetch_add(1, Ordering::SeqCst) == 0 {
                panic!("bad tensor shape");
            }
            jobs.iter().map(|_| Ok(vec![vec![1.0, 2.0]])).collect()
        });
        let (queue, _workers) = InferenceQueue::start_with(act, ONE_WORKER).unwrap();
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
        let release_rx = Mutex::new(release_rx);
        let sizes = Arc::new(Mutex::new(Vec::new()));
        let seen = sizes.clone();
        let act: Act = Arc::new(move |jobs: &mut [Job]| {
            seen.lock().unwrap().push(jobs.len());
            if seen.lock().unwrap().len() == 1 {
                started_tx.send(()).unwrap();
                release_rx.lock().unwrap().recv().unwrap();
            }
            if jobs.iter().any(|job| job.rng.get_seed()[0] == 13) {
                panic!("request 13 is malformed");
            }
            jobs.iter()
                .map(|job| Ok(vec![vec![f32::from(job.rng.get_seed()[0])]]))
                .collect()
        });
        let (queue, _workers) = InferenceQueue::start_with(act, ONE_WORKER).unwrap();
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
        assert!(
            answers[1]
                .result
                .as_ref()
                .unwrap_err()
                .contains("request 13 is malformed")
        );
        assert_eq!(answers[2].result.as_ref().unwrap().actions, vec![vec![4.0]]);
        // [first alone, the three together (panicked), then each of the three again alone]
        assert_eq!(*sizes.lock().unwrap(), vec![1, 3, 1, 1, 1]);
        assert_eq!(answers[0].result.as_ref().unwrap().batch_size, 3);
    }

    /// Two workers answer two jobs at once: the first holds its worker until the second has
    /// been answered by the other.
    #[test]
    fn two_workers_answer_two_clients_at_once() {
        let (second_done_tx, second_done_rx) = mpsc::channel::<()>();
        let second_done_rx = Mutex::new(second_done_rx);
        let act: Act = Arc::new(move |jobs: &mut [Job]| {
            if jobs[0].rng.get_seed()[0] == 1 {
                second_done_rx
                    .lock()
                    .unwrap()
                    .recv_timeout(Duration::from_secs(20))
                    .expect("the second job was answered meanwhile");
            }
            jobs.iter().map(|_| Ok(Vec::new())).collect()
        });
        let workers = Workers {
            threads: 2,
            max_batch: 1,
        };
        let (queue, _workers) = InferenceQueue::start_with(act, workers).unwrap();
        let first = {
            let queue = queue.clone();
            std::thread::spawn(move || ask(&queue, 1))
        };
        std::thread::sleep(Duration::from_millis(100));
        assert!(ask(&queue, 2).result.is_ok());
        second_done_tx.send(()).unwrap();
        assert!(first.join().unwrap().result.is_ok());
    }

    #[test]
    fn the_queue_reports_a_worker_that_is_gone() {
        let act: Act = Arc::new(|jobs: &mut [Job]| jobs.iter().map(|_| Ok(Vec::new())).collect());
        let (queue, workers) = InferenceQueue::start_with(act, ONE_WORKER).unwrap();
        assert!(queue.is_alive());
        // Dropping every sender ends the workers' loop, as a dead thread would.
        let alive = queue.alive.clone();
        drop(queue);
        workers.into_iter().for_each(|w| w.join().unwrap());
        assert!(!alive.load(Ordering::SeqCst));
    }
}
