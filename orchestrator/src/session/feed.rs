//! A streamed schedule's windows put ahead of a trial's clock, and their acknowledgements
//! watched: a window every node has not taken in time is a lost window, which stops the
//! performance as a lost clock does. Pure: the session gives it the time, the bus put and the
//! acknowledgements that came.

use guqin_core::protocol::streaming::{LOOKAHEAD_S, REPUT_S};
use guqin_core::protocol::{Node, Schedule, ScheduleAck, ScheduleWindow};

/// A window put and not yet taken by every node.
struct Awaiting {
    /// Where it is in the trial's windows.
    at: usize,
    /// When it was first put and last put, s after T0.
    first: f64,
    last: f64,
    /// The nodes that have not taken it.
    waiting: Vec<Node>,
}

/// The windows of one trial.
pub struct Feed<'a> {
    head: &'a Schedule,
    windows: &'a [ScheduleWindow],
    run_id: String,
    /// The next window to put.
    next: usize,
    /// Windows put and not yet taken by every node.
    awaiting: Vec<Awaiting>,
    /// The nodes that take every window.
    takers: &'a [Node],
    /// A window not taken by every node this long after its first put is lost, s (the rig's
    /// `waits.window_ack_s`, shorter than `LOOKAHEAD_S`).
    ack_s: f64,
}

impl<'a> Feed<'a> {
    pub fn new(
        head: &'a Schedule,
        windows: &'a [ScheduleWindow],
        run_id: &str,
        takers: &'a [Node],
        ack_s: f64,
    ) -> Self {
        Feed { head, windows, run_id: run_id.to_owned(), next: 0, awaiting: Vec::new(), takers, ack_s }
    }

    /// At `t` (s after T0): puts each window due by then (`LOOKAHEAD_S` ahead of its first
    /// command), counts the acknowledgements that came, puts again every `REPUT_S` what is not
    /// yet taken, and says why the performance must stop if a window was refused or is lost (not
    /// taken by every node `ack_s` after it was first put; a put that fails is retried
    /// until then).
    pub fn pump(
        &mut self,
        t: f64,
        put: &mut dyn FnMut(&ScheduleWindow) -> Result<(), String>,
        acks: impl IntoIterator<Item = ScheduleAck>,
    ) -> Result<(), String> {
        while self.windows.get(self.next).is_some_and(|w| w.put_at(self.head) <= t) {
            if let Err(e) = put(&self.for_run(self.next)) {
                tracing::warn!(window = self.windows[self.next].index, error = %e, "window not put; retried");
                break;
            }
            self.awaiting.push(Awaiting { at: self.next, first: t, last: t, waiting: self.takers.to_vec() });
            self.next += 1;
        }
        for a in acks.into_iter().filter(|a| a.schedule_id == self.head.id) {
            let Some(index) = a.window else { continue };
            if let Some(reason) = a.refused {
                return Err(format!("{} refused window {index} of schedule {}: {reason}", a.node, self.head.id));
            }
            if let Some(w) = self.awaiting.iter_mut().find(|w| self.windows[w.at].index == index) {
                w.waiting.retain(|n| *n != a.node);
            }
        }
        self.awaiting.retain(|w| !w.waiting.is_empty());
        if let Some(late) = self.awaiting.iter().find(|w| t - w.first > self.ack_s) {
            let who: Vec<&str> = late.waiting.iter().map(|n| n.name()).collect();
            return Err(format!(
                "window {} of schedule {} lost: not acknowledged by {} {} s after it was put (waits.window_ack_s)",
                self.windows[late.at].index,
                self.head.id,
                who.join(", "),
                self.ack_s
            ));
        }
        for i in 0..self.awaiting.len() {
            if t - self.awaiting[i].last >= REPUT_S {
                let w = self.for_run(self.awaiting[i].at);
                match put(&w) {
                    Ok(()) => tracing::warn!(window = w.index, "window not yet acknowledged; put again"),
                    Err(e) => tracing::warn!(window = w.index, error = %e, "window not put again"),
                }
                self.awaiting[i].last = t;
            }
        }
        match self.windows.get(self.next) {
            Some(w) if w.starts_at(self.head) - t < LOOKAHEAD_S - self.ack_s => {
                Err(format!("window {} of schedule {} could not be put in time", w.index, self.head.id))
            }
            _ => Ok(()),
        }
    }

    /// Windows put so far.
    pub fn put(&self) -> usize {
        self.next
    }

    fn for_run(&self, at: usize) -> ScheduleWindow {
        ScheduleWindow { run_id: self.run_id.clone(), ..self.windows[at].clone() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::instrument::Articulation;
    use guqin_core::protocol::fixtures;
    use guqin_core::protocol::streaming::WINDOW_S;

    const TAKERS: [Node; 2] = [Node::ArmLeft, Node::Audio];
    /// The shipped rig's `waits.window_ack_s`.
    const ACK_S: f64 = 1.0;

    fn split() -> (Schedule, Vec<ScheduleWindow>) {
        let events = (1..=8).map(|i| fixtures::event(i, 5, Articulation::Open, i as f64 * 0.5)).collect();
        fixtures::schedule(events, -1.0, 5.0).windows(WINDOW_S)
    }

    fn ack(node: Node, w: &ScheduleWindow) -> ScheduleAck {
        ScheduleAck::of_window(node, w, Ok::<(), String>(()))
    }

    /// A put that keeps what it is given.
    fn keep(sent: &mut Vec<ScheduleWindow>) -> impl FnMut(&ScheduleWindow) -> Result<(), String> + '_ {
        |w| {
            sent.push(w.clone());
            Ok(())
        }
    }

    #[test]
    fn windows_go_out_a_lookahead_ahead_of_the_clock_for_the_run() {
        let (head, windows) = split();
        let mut feed = Feed::new(&head, &windows, "1-2", &TAKERS, ACK_S);
        let mut sent = Vec::new();
        feed.pump(-2.5, &mut keep(&mut sent), []).unwrap();
        let ahead = |w: &ScheduleWindow| w.starts_at(&head) - -2.5;
        assert_eq!(sent.len(), 2, "windows 1 and 2 start by -0.5 s");
        assert!(sent.iter().all(|w| ahead(w) <= LOOKAHEAD_S && w.run_id == "1-2"));
        assert!(ahead(&windows[sent.len()]) > LOOKAHEAD_S, "the next is not due yet");
    }

    #[test]
    fn a_window_every_node_took_is_done_and_one_a_node_did_not_take_is_lost() {
        let (head, windows) = split();
        let mut feed = Feed::new(&head, &windows, "1-1", &TAKERS, ACK_S);
        let mut sent = Vec::new();
        feed.pump(-2.5, &mut keep(&mut sent), []).unwrap();
        let acks: Vec<ScheduleAck> = sent.iter().flat_map(|w| [ack(Node::ArmLeft, w), ack(Node::Audio, w)]).collect();
        feed.pump(-2.0, &mut keep(&mut sent), acks).unwrap();
        assert_eq!(sent.len(), 4);
        let only_arm = sent[2..].iter().map(|w| ack(Node::ArmLeft, w)).collect::<Vec<_>>();
        let lost = feed.pump(-2.0 + ACK_S + 0.01, &mut |_| Ok(()), only_arm).unwrap_err();
        assert!(lost.starts_with("window 3 of schedule 1 lost: not acknowledged by audio"), "{lost}");
    }

    #[test]
    fn a_window_not_yet_taken_is_put_again_until_taken_and_only_then() {
        let (head, windows) = split();
        let mut feed = Feed::new(&head, &windows, "1-1", &TAKERS, ACK_S);
        let mut sent = Vec::new();
        feed.pump(-2.5, &mut keep(&mut sent), []).unwrap();
        assert_eq!(sent.len(), 2);
        let first = sent[0].clone();
        // Window 1 taken by both, window 2 by the arm only: window 2 alone goes again.
        let acks = [ack(Node::ArmLeft, &first), ack(Node::Audio, &first), ack(Node::ArmLeft, &sent[1])];
        let mut again = Vec::new();
        feed.pump(-2.5 + REPUT_S, &mut keep(&mut again), acks).unwrap();
        let indices: Vec<u32> = again.iter().map(|w| w.index).collect();
        assert_eq!(indices.iter().filter(|i| **i == 2).count(), 1, "{indices:?}");
        assert!(!indices.contains(&1), "{indices:?}");
        assert_eq!(again.iter().find(|w| w.index == 2).unwrap(), &sent[1], "the same window, for the same run");
        // Taken after its re-put: it is not lost, and goes no more.
        let mut later = Vec::new();
        feed.pump(-2.5 + ACK_S + 0.01, &mut keep(&mut later), [ack(Node::Audio, &sent[1])]).unwrap();
        assert!(later.iter().all(|w| w.index != 2), "{:?}", later.iter().map(|w| w.index).collect::<Vec<_>>());
    }

    #[test]
    fn a_refused_window_stops_with_the_reason_and_a_put_that_keeps_failing_is_said() {
        let (head, windows) = split();
        let mut feed = Feed::new(&head, &windows, "1-1", &TAKERS, ACK_S);
        feed.pump(-2.5, &mut |_| Ok(()), []).unwrap();
        let refused = ScheduleAck::of_window(
            Node::ArmLeft,
            &windows[0],
            Err(guqin_core::protocol::InvalidWindow::OutOfTurn { index: 1, expected: 2 }),
        );
        let said = feed.pump(-2.4, &mut |_| Ok(()), [refused]).unwrap_err();
        assert!(said.contains("refused window 1") && said.contains("came where window 2 was due"), "{said}");
        let mut failing = Feed::new(&head, &windows, "1-1", &TAKERS, ACK_S);
        assert!(failing.pump(-2.5, &mut |_| Err("no route".into()), []).is_ok(), "retried while there is time");
        let late = failing.pump(-1.0, &mut |_| Err("no route".into()), []).unwrap_err();
        assert!(late.contains("could not be put in time"), "{late}");
        assert_eq!(failing.put(), 0);
    }
}
