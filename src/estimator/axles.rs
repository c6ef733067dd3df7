//! Front and rear: the one shape of every per-axle quantity (loads, forces, slip angles, tire
//! models, filters), so that no value travels as a bare `[f64; 2]` whose order a reader must
//! remember; and left and right ([`Sides`]), for what differs between an axle's two wheels
//! (their speeds, loads and slips).

use std::ops::{Index, IndexMut};

/// One value per axle; a number unless said otherwise.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Axles<T = f64> {
    pub front: T,
    pub rear: T,
}

/// Names one axle, for code that does the same to both in turn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axle {
    Front,
    Rear,
}

impl Axle {
    /// Both axles, front first.
    pub const BOTH: [Axle; 2] = [Axle::Front, Axle::Rear];
}

impl<T> Axles<T> {
    pub const fn new(front: T, rear: T) -> Self {
        Axles { front, rear }
    }

    /// The same value on both axles.
    pub fn both(value: T) -> Self
    where
        T: Clone,
    {
        Axles {
            front: value.clone(),
            rear: value,
        }
    }

    /// `f` applied to each axle's value, front first.
    pub fn map<U>(self, mut f: impl FnMut(T) -> U) -> Axles<U> {
        Axles {
            front: f(self.front),
            rear: f(self.rear),
        }
    }

    /// The values of two per-axle quantities side by side.
    pub fn zip<U>(self, other: Axles<U>) -> Axles<(T, U)> {
        Axles {
            front: (self.front, other.front),
            rear: (self.rear, other.rear),
        }
    }

    pub fn as_ref(&self) -> Axles<&T> {
        Axles {
            front: &self.front,
            rear: &self.rear,
        }
    }
}

impl<T> Index<Axle> for Axles<T> {
    type Output = T;

    fn index(&self, axle: Axle) -> &T {
        match axle {
            Axle::Front => &self.front,
            Axle::Rear => &self.rear,
        }
    }
}

impl<T> IndexMut<Axle> for Axles<T> {
    fn index_mut(&mut self, axle: Axle) -> &mut T {
        match axle {
            Axle::Front => &mut self.front,
            Axle::Rear => &mut self.rear,
        }
    }
}

/// One value per side of an axle, left and right as the driver sits (ISO 8855: `y` to the
/// left).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sides<T = f64> {
    pub left: T,
    pub right: T,
}

impl<T> Sides<T> {
    pub const fn new(left: T, right: T) -> Self {
        Sides { left, right }
    }

    /// The same value on both sides.
    pub fn both(value: T) -> Self
    where
        T: Clone,
    {
        Sides {
            left: value.clone(),
            right: value,
        }
    }

    /// `f` applied to each side's value, left first.
    pub fn map<U>(self, mut f: impl FnMut(T) -> U) -> Sides<U> {
        Sides {
            left: f(self.left),
            right: f(self.right),
        }
    }

    /// The values of two per-side quantities side by side.
    pub fn zip<U>(self, other: Sides<U>) -> Sides<(T, U)> {
        Sides {
            left: (self.left, other.left),
            right: (self.right, other.right),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_zip_and_index_keep_the_axles_apart() {
        let loads = Axles::new(6000.0, 4000.0);
        let confidence = Axles::new(1.0, 0.5);
        let weights = loads.zip(confidence).map(|(l, c)| l * c);
        assert_eq!(weights, Axles::new(6000.0, 2000.0));
        assert_eq!(weights[Axle::Rear], 2000.0);
        let mut forces = Axles::both(0.0);
        forces[Axle::Front] = 1.0;
        assert_eq!(forces, Axles::new(1.0, 0.0));
    }
}
