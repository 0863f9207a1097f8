"""The QA pixel canvas: ticks, exact image pasting, strings drawn by PIL."""

import numpy as np


def test_nice_ticks_and_labels():
    from pipeline.reporting.canvas import nice_ticks, tick_labels

    assert list(nice_ticks(0.0, 2.95, 7)) == [0.0, 0.5, 1.0, 1.5, 2.0, 2.5]
    assert list(nice_ticks(-75.0, 35.0, 7)) == [-60.0, -40.0, -20.0, 0.0, 20.0]
    assert len(nice_ticks(57.3, 61.8, 8)) <= 8 and nice_ticks(5.0, 5.0).tolist() == [5.0]
    assert tick_labels([0.0, 0.5, 1.0]) == ["0.0", "0.5", "1.0"]
    assert tick_labels([-40.0, 0.0, 40.0]) == ["-40", "0", "40"]


def test_canvas_pastes_images_exactly_and_writes_strings():
    import cv2

    from pipeline.reporting.canvas import Canvas, Panel

    cv = Canvas(300, 200)
    p = Panel(cv, (40, 20, 200, 120), (0.0, 1.0), (0.0, 1.0))
    p.frame([0.0, 0.5, 1.0], [0.0, 1.0], grid="xy")
    p.line([0.0, 1.0], [0.0, 1.0], color="#c00")
    p.ylabel("upwards")
    cv.text(150, 180, "a string", 9.0, anchor="mm")
    thumb = np.random.default_rng(0).integers(0, 255, (20, 30, 3), dtype=np.uint8)
    cv.image(5, 170, thumb)
    img = cv2.imdecode(np.frombuffer(cv.png(), np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    assert img.shape == (200, 300, 3)
    assert np.array_equal(img[170:190, 5:35], thumb)  # not resampled
    assert (img[172:188, 110:190] < 128).any()  # the string
    assert (img[60:100, 2:20] < 128).any()  # the rotated label left of the box
