from mcaframe.scenes import Scene
class Sliding(Scene):
    name = "sliding"
