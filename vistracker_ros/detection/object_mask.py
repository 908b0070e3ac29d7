"""The object's mask without an upstream segmenter: given once (a box or a mask), then carried
from frame to frame and refined on each image.

Each frame: the previous mask is moved by the median optical flow of corners inside it
(OpenCV's pyramidal Lucas–Kanade), or replaced by a seed the caller gives (the tracked pose's
silhouette, after a loss); around it a trimap (sure object well inside, probable object near,
probable background in a band, background beyond; the person's pixels are background) is
refined by GrabCut on a crop around the object. When that mask comes out nearly empty or grows
out of all proportion (the flow followed something else, the object went behind the person),
the object is searched for by its colours (a hue–saturation histogram of the object against
its surroundings, learnt on good frames) in a window around where it was heading, which
widens with every frame it stays lost.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vistracker_ros.detection.person import DetectorError

__all__ = ["MaskTrack", "ObjectMaskTracker", "mask_box", "parse_box"]

H_BINS, S_BINS = 30, 32            # the colour model's hue and saturation bins
PERSON_STAND_IN = (255, 0, 255)    # what GrabCut sees of the person's pixels
MAX_GRABCUT_PIXELS = 8000          # a larger crop is segmented at a lower resolution


def parse_box(text: str | list | tuple, image_size: tuple[int, int] | None = None) -> tuple[int, int, int, int]:
    """"x,y,w,h" (px) or a 4-list → (x, y, w, h) ints; checked against ``image_size`` (width, height)."""
    try:
        values = [float(v) for v in (text.split(",") if isinstance(text, str) else text)]
    except ValueError:
        values = []
    if len(values) != 4 or values[2] <= 0 or values[3] <= 0:
        raise DetectorError(f"object box {text!r}: give x,y,w,h in pixels with w, h > 0")
    x, y, w, h = (int(round(v)) for v in values)
    if image_size is not None:
        width, height = image_size
        if x >= width or y >= height or x + w <= 0 or y + h <= 0:
            raise DetectorError(f"object box {text!r} lies outside the {width}x{height} image")
    return x, y, w, h


@dataclass
class MaskTrack:
    """One frame's object mask (H, W) bool; ``lost``: the tracker found no object (``reason`` says why)."""

    mask: np.ndarray
    lost: bool = False
    reason: str = ""


class ObjectMaskTracker:
    """Tracks one object's visible mask.

    ``band``: the trimap's probable band, as a fraction of the mask's size (√area); ``reach``:
    how far around it (the same fraction) the object's colours count as probably the object;
    ``iterations``: GrabCut's; ``min_pixels``: a smaller mask is a lost object; ``max_growth``:
    a mask this many times the good masks' (slowly averaged) size is a lost object (it leaked into
    the background), and so is one whose pixels are less than ``min_colour_share`` of the
    object's colours. ``segmenter``: a ``detection.segmenter.MaskSegmenter`` segments each frame
    from the expected mask instead of GrabCut (None: GrabCut).
    """

    def __init__(self, band: float = 0.15, reach: float = 0.6, iterations: int = 2, min_pixels: int = 40,
                 max_growth: float = 2.5, min_colour_share: float = 0.5, seed: int = 0, segmenter=None) -> None:
        self.segmenter = segmenter
        self.band, self.reach, self.iterations, self.min_colour_share = band, reach, iterations, min_colour_share
        self.min_pixels, self.max_growth = min_pixels, max_growth
        self.seed = seed
        self.previous: np.ndarray | None = None   # the last good mask
        self._box: tuple[int, int, int, int] | None = None
        self._gray: np.ndarray | None = None
        self._velocity = np.zeros(2)              # px per frame of the mask's centre
        self._area = 0.0                          # the good masks' area, slowly averaged
        self._peak = 0.0                          # their largest, slowly forgotten: the object's size unoccluded
        self._colours: np.ndarray | None = None   # P(object | hue, saturation), (H_BINS, S_BINS), recent
        self._first_colours: np.ndarray | None = None  # the same from the start: an anchor against drift
        self.lost_frames = 0

    @property
    def started(self) -> bool:
        return self.previous is not None or self._box is not None

    def start(self, box=None, mask: np.ndarray | None = None) -> None:
        """From a box (x, y, w, h) px, or a mask (H, W): the next ``track`` segments inside it."""
        if (box is None) == (mask is None):
            raise DetectorError("start the object mask tracker from a box or from a mask (one of them)")
        self._gray = None
        if mask is not None:
            mask = np.asarray(mask).astype(bool)
            if mask.sum() < self.min_pixels:
                raise DetectorError(f"the object's starting mask has {int(mask.sum())} pixels, fewer than "
                                    f"{self.min_pixels}")
            self.previous, self._box = mask, None
        else:
            self.previous, self._box = None, parse_box(box)

    def track(self, rgb: np.ndarray, person_mask: np.ndarray | None = None,
              seed_mask: np.ndarray | None = None) -> MaskTrack:
        """(H, W, 3) uint8 RGB, the person's (H, W) mask → this frame's object mask.
        ``seed_mask``: where the object is expected (e.g. the tracked pose projected); it
        replaces the previous mask as the starting guess."""
        if not self.started:
            raise DetectorError("the object mask tracker has no start: give an object box or mask first")
        rgb = np.ascontiguousarray(rgb, np.uint8)
        h, w = rgb.shape[:2]
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        person = np.zeros((h, w), bool) if person_mask is None else np.asarray(person_mask).astype(bool)
        if person.shape != (h, w):
            raise DetectorError(f"person mask {person.shape} does not match the image {(h, w)}")
        if self._box is not None:
            prior, box_start = self._box_prior(w, h), True
        elif seed_mask is not None and np.asarray(seed_mask).sum() >= self.min_pixels:
            prior, box_start = np.asarray(seed_mask).astype(bool), False
        else:
            prior, box_start = self._moved(self.previous, gray), False
        self._gray = gray
        # A leak grows the mask a little each frame: sizes are checked against the object's size
        # unoccluded (a run of frames behind the person shrinks the average, not the object).
        reference = int(max(self._area, self._peak)) if self._area else int(prior.sum())
        mask, why = self._segment(rgb, prior, person, box_start, reference)
        if not box_start and (why or mask.sum() < 0.5 * reference):
            # Lost, or a fragment left (the person walked in front and the object moved on):
            # the object's colours near where it was heading find the rest.
            found = self._search(rgb, person, reference)
            if found is not None:
                again, why_again = self._segment(rgb, found, person, False, reference)
                if not why_again and (why or again.sum() > mask.sum()):
                    mask, why = again, why_again
        if why:
            return self._lose(h, w, why)
        if self.previous is not None and not self.lost_frames:
            self._velocity = 0.5 * self._velocity + 0.5 * (_centre(mask) - _centre(self.previous))
        if box_start or 0.6 * reference <= mask.sum() <= 1.6 * reference:  # a mask in doubt teaches nothing
            self._learn_colours(rgb, mask, person)
        self._area = mask.sum() if not self._area else 0.9 * self._area + 0.1 * mask.sum()
        self._peak = max(float(mask.sum()), 0.995 * self._peak)
        self.previous, self._box, self.lost_frames = mask, None, 0
        return MaskTrack(mask)

    def _segment(self, rgb, prior, person, box_start: bool, reference: int) -> tuple[np.ndarray, str]:
        """GrabCut (or the segmenter) from ``prior``; the mask and, if it is not the object's, why."""
        if self.segmenter is None:
            mask = self._grabcut(rgb, prior, person, box_start)
        else:
            mask = _keep_touching(self.segmenter.segment(rgb, prior, person), prior)
        area = int(mask.sum())
        if area < self.min_pixels:
            return mask, f"the mask came out with {area} pixels"
        if not box_start and area > self.max_growth * max(reference, self.min_pixels):
            return mask, f"the mask grew from {reference} to {area} pixels"
        if self._colours is not None:
            # A mask that leaked into the floor or the wall is mostly of their colours.
            x0, y0, x1, y1 = mask_box(mask)
            prob = self._object_probability(rgb[y0:y1, x0:x1])
            share = float((prob[mask[y0:y1, x0:x1]] > 0.5).mean())
            if share < self.min_colour_share:
                return mask, f"only {100 * share:.0f} % of the mask has the object's colours"
        return mask, ""

    @property
    def colours(self) -> np.ndarray | None:
        """P(object | hue, saturation) (H_BINS, S_BINS) float32: the start's and the recent frames' alike."""
        if self._colours is None:
            return None
        return (0.5 * self._first_colours + 0.5 * self._colours).astype(np.float32)

    def _object_probability(self, rgb: np.ndarray) -> np.ndarray:
        """(h, w, 3) uint8 RGB crop → (h, w) float32 P(object) of each pixel's hue and saturation."""
        hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV)
        return cv2.calcBackProject([hsv], [0, 1], self.colours, [0, 180, 0, 256], 1)

    def _learn_colours(self, rgb: np.ndarray, mask: np.ndarray, person: np.ndarray) -> None:
        """Updates P(object | hue, saturation) from the object against a band around it."""
        r = max(5, int(round(0.5 * np.sqrt(mask.sum()))))
        bx0, by0, bx1, by1 = mask_box(mask)
        y0, y1 = max(by0 - r, 0), min(by1 + r, mask.shape[0])
        x0, x1 = max(bx0 - r, 0), min(bx1 + r, mask.shape[1])
        inside = mask[y0:y1, x0:x1]
        band = (cv2.dilate(inside.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)) > 0) & ~inside
        hsv = cv2.cvtColor(np.ascontiguousarray(rgb[y0:y1, x0:x1]), cv2.COLOR_RGB2HSV)
        hist = lambda m: cv2.calcHist([hsv], [0, 1], m.astype(np.uint8), [H_BINS, S_BINS], [0, 180, 0, 256])  # noqa: E731
        obj, bg = hist(inside), hist(band | person[y0:y1, x0:x1])
        obj, bg = obj / max(obj.sum(), 1.0), bg / max(bg.sum(), 1.0)
        ratio = obj / (obj + bg + 1e-6)
        if self._first_colours is None:
            self._first_colours = ratio
        self._colours = ratio if self._colours is None else 0.95 * self._colours + 0.05 * ratio

    def _search(self, rgb: np.ndarray, person: np.ndarray, reference: int) -> np.ndarray | None:
        """The blob of the object's colours nearest to where it was heading, of a plausible size;
        None if there is none (or nothing learnt yet)."""
        if self._colours is None or self.previous is None:
            return None
        h, w = person.shape
        size = np.sqrt(max(reference, self.min_pixels))
        centre = _centre(self.previous) + self._velocity * (self.lost_frames + 1)
        # Widening with each frame lost; from the sixth on, the whole image.
        half = size * (2.0 + self.lost_frames) if self.lost_frames < 5 else float(max(h, w))
        x0, x1 = int(max(centre[0] - half, 0)), int(min(centre[0] + half, w))
        y0, y1 = int(max(centre[1] - half, 0)), int(min(centre[1] + half, h))
        if x1 - x0 < 2 or y1 - y0 < 2:
            return None
        prob = self._object_probability(rgb[y0:y1, x0:x1])
        likely = (prob > 0.6) & ~person[y0:y1, x0:x1]
        likely = cv2.morphologyEx(likely.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        n, labels, stats, centres = cv2.connectedComponentsWithStats(likely, connectivity=8)
        best, best_d = None, np.inf
        for k in range(1, n):
            area = stats[k, cv2.CC_STAT_AREA]
            if not 0.2 * reference <= area <= self.max_growth * reference or area < self.min_pixels:
                continue
            d = np.hypot(*(centres[k] + (x0, y0) - centre))
            if d < best_d:
                best, best_d = k, d
        if best is None:
            return None
        out = np.zeros((h, w), bool)
        out[y0:y1, x0:x1] = labels == best
        return out

    def _lose(self, h: int, w: int, reason: str) -> MaskTrack:
        self.lost_frames += 1
        return MaskTrack(np.zeros((h, w), bool), lost=True, reason=reason)

    def _box_prior(self, w: int, h: int) -> np.ndarray:
        x, y, bw, bh = self._box
        prior = np.zeros((h, w), bool)
        prior[max(y, 0):min(y + bh, h), max(x, 0):min(x + bw, w)] = True
        return prior

    def _moved(self, mask: np.ndarray, gray: np.ndarray) -> np.ndarray:
        """The previous mask shifted by the median flow of its corners from the previous frame."""
        if self._gray is None or self._gray.shape != gray.shape:
            return mask
        box = mask_box(mask)
        if box is None:
            return mask
        # Corners on and just around the object, found in its box alone (the whole image costs 6 ms).
        y0, y1 = max(box[1] - 4, 0), min(box[3] + 4, mask.shape[0])
        x0, x1 = max(box[0] - 4, 0), min(box[2] + 4, mask.shape[1])
        region = cv2.dilate(mask[y0:y1, x0:x1].astype(np.uint8), np.ones((5, 5), np.uint8))
        corners = cv2.goodFeaturesToTrack(np.ascontiguousarray(self._gray[y0:y1, x0:x1]), maxCorners=60,
                                          qualityLevel=0.01, minDistance=4, mask=region)
        if corners is None or len(corners) < 3:
            return mask
        corners = (corners + np.float32([x0, y0])).astype(np.float32)
        moved, status, _ = cv2.calcOpticalFlowPyrLK(self._gray, gray, corners, None, winSize=(21, 21), maxLevel=3)
        ok = status.ravel() == 1
        if ok.sum() < 3:
            return mask
        dx, dy = np.median((moved - corners)[ok].reshape(-1, 2), axis=0)
        shift = np.float32([[1, 0, dx], [0, 1, dy]])
        return cv2.warpAffine(mask.astype(np.uint8), shift, mask.shape[::-1], flags=cv2.INTER_NEAREST) > 0

    def _grabcut(self, rgb: np.ndarray, prior: np.ndarray, person: np.ndarray, box_start: bool) -> np.ndarray:
        """The object's mask (H, W) bool from the trimap around ``prior``, on a crop around it."""
        h, w = prior.shape
        ys, xs = np.nonzero(prior)
        if not len(ys):
            return np.zeros((h, w), bool)
        area = len(ys)
        r = max(3, int(round(self.band * np.sqrt(area))))
        # The background band reaches as far as the object may have turned or swung in a frame.
        r_far = max(2 * r, int(round(self.reach * np.sqrt(area))))
        pad = r_far + 2 * r
        y0, y1 = max(ys.min() - pad, 0), min(ys.max() + pad + 1, h)
        x0, x1 = max(xs.min() - pad, 0), min(xs.max() + pad + 1, w)
        u8 = prior[y0:y1, x0:x1].astype(np.uint8)
        disc = lambda radius: cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))  # noqa: E731
        near = cv2.dilate(u8, disc(r)) > 0
        far = cv2.dilate(u8, disc(r_far)) > 0
        trimap = np.full(u8.shape, cv2.GC_BGD, np.uint8)
        trimap[far] = cv2.GC_PR_BGD
        trimap[near] = cv2.GC_PR_FGD
        if box_start:  # a box's corners may be background, its centre is the object's
            inner = np.zeros(u8.shape, np.uint8)
            centre = (int(round(xs.mean())) - x0, int(round(ys.mean())) - y0)
            axes = (max(1, int(0.2 * (np.ptp(xs) + 1))), max(1, int(0.2 * (np.ptp(ys) + 1))))
            cv2.ellipse(inner, centre, axes, 0, 0, 360, 1, -1)
            trimap[inner > 0] = cv2.GC_FGD
        else:
            trimap[cv2.erode(u8, disc(r)) > 0] = cv2.GC_FGD
        image = rgb[y0:y1, x0:x1].copy()
        if self._colours is not None and not box_start:
            # Pixels of the object's colours near it are probably the object: a mask that lost a
            # part (a shadow, a moment behind the person) grows back into it.
            prob = self._object_probability(image)
            trimap[(prob > 0.6) & (trimap == cv2.GC_PR_BGD)] = cv2.GC_PR_FGD
        behind = person[y0:y1, x0:x1]
        trimap[behind] = cv2.GC_BGD
        if not np.isin(trimap, (cv2.GC_FGD, cv2.GC_PR_FGD)).any():
            return np.zeros((h, w), bool)
        if not np.isin(trimap, (cv2.GC_BGD, cv2.GC_PR_BGD)).any():
            return _keep_touching(_crop_back(np.isin(trimap, (cv2.GC_FGD, cv2.GC_PR_FGD)), (h, w), y0, x0), prior)
        # The person's pixels are background, but their colours must not teach the background
        # model (a dark sleeve would take the object's shadowed side with it): one colour seen
        # nowhere else stands in for them.
        image[behind] = PERSON_STAND_IN
        # GrabCut's time grows with the crop's pixels: a large object is segmented at a lower
        # resolution (its outline loses a pixel or two, the time stays near 10 ms).
        scale = min(1.0, np.sqrt(MAX_GRABCUT_PIXELS / trimap.size))
        work = trimap
        if scale < 1.0:
            small = (max(2, int(round(trimap.shape[1] * scale))), max(2, int(round(trimap.shape[0] * scale))))
            work = cv2.resize(trimap, small, interpolation=cv2.INTER_NEAREST)
            image = cv2.resize(image, small, interpolation=cv2.INTER_NEAREST)
        # GrabCut's GMMs start from k-means with OpenCV's global RNG: seeded, runs repeat exactly.
        cv2.setRNGSeed(self.seed)
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        try:
            cv2.grabCut(image, work, None, bgd, fgd, self.iterations, cv2.GC_INIT_WITH_MASK)
        except cv2.error:  # too few pixels of one kind for its colour models: keep the trimap's guess
            pass
        fg = np.isin(work, (cv2.GC_FGD, cv2.GC_PR_FGD))
        if scale < 1.0:
            fg = (cv2.resize(fg.astype(np.float32), trimap.shape[::-1], interpolation=cv2.INTER_LINEAR) > 0.5) & ~behind
        return _keep_touching(_crop_back(fg, (h, w), y0, x0), prior)


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(H, W) bool → the box x0, y0, x1, y1 (px, end exclusive) of its pixels; None if empty.
    OpenCV's, since np.nonzero over a 640×480 mask costs 0.7 ms and a frame needs several."""
    x, y, w, h = cv2.boundingRect(np.ascontiguousarray(mask, np.uint8))
    return (x, y, x + w, y + h) if w else None


def _centre(mask: np.ndarray) -> np.ndarray:
    m = cv2.moments(np.ascontiguousarray(mask, np.uint8), binaryImage=True)
    return np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]]) if m["m00"] else np.zeros(2)


def _crop_back(crop: np.ndarray, shape: tuple[int, int], y0: int, x0: int) -> np.ndarray:
    out = np.zeros(shape, bool)
    out[y0:y0 + crop.shape[0], x0:x0 + crop.shape[1]] = crop
    return out


def _keep_touching(mask: np.ndarray, prior: np.ndarray) -> np.ndarray:
    """The connected parts of ``mask`` that overlap ``prior``: specks GrabCut finds in the
    background band are not the object."""
    n, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    if n <= 2:
        return mask
    keep = np.unique(labels[prior & mask])
    keep = keep[keep > 0]
    return np.isin(labels, keep) if len(keep) else mask
